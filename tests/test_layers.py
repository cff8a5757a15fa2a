"""The package's import directions, read from the source (every `import`, at the top or inside a
function): model → codegen → verify, and inside verify the parts its __init__ docstrings name.

The oracle above all: it is what the C is checked against, so it may take from the code under
test only the design model (hexagen.model) and the numbers it is handed."""

from __future__ import annotations

import ast

import pytest

from conftest import ROOT

PARTS = ("model", "codegen", "verify.oracle", "verify.flight", "verify.campaign", "verify.target",
         "verify.px4", "verify.build", "verify.mutation", "cli")

ALLOWED = {
    "model": set(),
    "codegen": {"model"},
    "verify.build": set(),
    "verify.mutation": set(),
    "verify.oracle": {"model"},
    "verify.flight": {"model", "codegen", "verify.build"},
    "verify.campaign": {"model", "codegen", "verify.build", "verify.flight"},
    "verify.target": {"model", "codegen", "verify.build", "verify.oracle", "verify.flight", "verify.campaign"},
    "verify.px4": {"model", "codegen", "verify.build", "verify.flight"},
    "cli": set(PARTS),  # the command line (__main__.py, every subcommand) sits on top of everything
}
"""What each part may import of hexagen (besides itself and the package root's `resource` and
`__version__`)."""


def part_of(module: str) -> str | None:
    """The part a dotted module name (without the leading `hexagen.`) belongs to."""
    if module in ("", "__main__"):
        return "cli"
    for p in sorted(PARTS, key=len, reverse=True):
        if module == p or module.startswith(p + "."):
            return p
    return None


def source_modules():
    """(module name, path) of every Python file of the package."""
    yield "__main__", ROOT / "__main__.py"
    for top in ("model", "codegen", "verify"):
        for path in sorted((ROOT / top).rglob("*.py")):
            rel = path.relative_to(ROOT).with_suffix("")
            parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
            yield ".".join(parts), path


def hexagen_imports(path):
    """Dotted names (without `hexagen.`) of the hexagen modules a file imports."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("hexagen."):
                    yield a.name[len("hexagen."):], node.lineno
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module == "hexagen":
                for a in node.names:  # `from hexagen import resource` is the root; a subpackage is a part
                    if a.name in ("model", "codegen", "verify"):
                        yield a.name, node.lineno
            elif node.module.startswith("hexagen."):
                base = node.module[len("hexagen."):]
                for a in node.names:  # `from hexagen.verify import build` imports hexagen.verify.build
                    yield (f"{base}.{a.name}" if part_of(f"{base}.{a.name}") else base), node.lineno


def violations():
    out = []
    for module, path in source_modules():
        mine = part_of(module)
        if mine is None:
            if module != "verify":  # the package's own __init__
                out.append(f"{path.relative_to(ROOT)}: belongs to no part of tests/test_layers.py")
            continue
        for imported, line in hexagen_imports(path):
            theirs = part_of(imported)
            if theirs is None or theirs == mine:
                continue
            if theirs not in ALLOWED[mine]:
                out.append(f"{path.relative_to(ROOT)}:{line}: {mine} imports {imported} ({theirs})")
    return out


def test_import_directions():
    assert violations() == []


def test_one_command_line_module():
    """Every subcommand lives in __main__.py: no other module builds an argument parser."""
    others = [str(p.relative_to(ROOT)) for _, p in source_modules()
              if p.name != "__main__.py" and "add_parser(" in p.read_text(encoding="utf-8")]
    assert others == []


def test_verify_top_level_is_small():
    """verify/ holds its parts as subpackages; at most about eight modules at its top level."""
    top = sorted(p.name for p in (ROOT / "verify").glob("*.py"))
    assert len(top) <= 8, top
    for pkg in ("oracle", "flight", "campaign", "target", "px4"):
        doc = ast.get_docstring(ast.parse((ROOT / "verify" / pkg / "__init__.py").read_text(encoding="utf-8")))
        assert doc and "may import" in doc.lower(), pkg


@pytest.mark.parametrize("line, part", [
    ("from hexagen.verify.flight import fly", "verify.flight"),
    ("from hexagen.verify import build", "verify.build"),
    ("import hexagen.codegen.design", "codegen"),
    ("from hexagen.verify.campaign.runner import execute", "verify.campaign"),
])
def test_the_checker_sees_each_form(tmp_path, line, part):
    """The checker itself: each import form is attributed to its part (a form it missed would
    let a wrong direction through unseen)."""
    f = tmp_path / "m.py"
    f.write_text(f"def g():\n    {line}\n")
    assert [part_of(m) for m, _ in hexagen_imports(f)] == [part]


LOADERS = {("model/airframe.py", "load_airframe"), ("model/airframe.py", "resolve_airframe"),
           ("verify/flight/scenarios.py", "airframe")}
"""The only functions below the command line that take an airframe's file or name: the loader
itself, and the scenarios' loader of the shipped airframes they name (once per process)."""


def test_airframes_travel_as_values():
    """Below the CLI an airframe is read once and passed on as an `Airframe` (path and sha256
    inside): no other function takes a parameter that names an airframe by a string or path."""
    bad = []
    for _, path in source_modules():
        rel = path.relative_to(ROOT).as_posix()
        if rel == "__main__.py":
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) or (rel, node.name) in LOADERS:
                continue
            for a in node.args.args + node.args.kwonlyargs:
                named = "airframe" in a.arg or a.arg in ("af", "af_path")
                ann = ast.unparse(a.annotation) if a.annotation else ""
                if named and (a.arg.endswith(("_path", "_file")) or any(t in ann for t in ("str", "Path"))):
                    bad.append(f"{rel}:{node.lineno}: {node.name}({a.arg}: {ann or '?'})")
    assert bad == []
