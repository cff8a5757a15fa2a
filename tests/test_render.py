"""Golden files, reproducibility, provenance, float literals and the atomic output folder."""

import json
import re
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT
from hexagen.codegen.render import (
    AIRFRAME_INDEPENDENT,
    MANIFEST,
    RENDER_LIST,
    OutputError,
    c_float,
    generate,
    render,
    write_tree,
)


def tree(folder):
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.mark.verify
def test_committed_generated_is_a_fresh_generation(tmp_path):
    """`generated/` must equal byte for byte what `make generate` produces now."""
    r = subprocess.run([sys.executable, "-m", "hexagen", "generate", "--airframe",
                        "model/airframes/s550.toml", "--out", str(tmp_path / "g")],
                       cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    fresh, committed = tree(tmp_path / "g"), tree(ROOT / "generated")
    assert sorted(fresh) == sorted(committed)
    for name in fresh:
        assert fresh[name] == committed[name], f"generated/{name} is stale: run `make generate`"


def test_two_generations_identical(designs, airframes):
    from hexagen.codegen.design import build_design

    for name, d in designs.items():
        assert render(d) == render(build_design(airframes[name])), name


def test_no_timestamps_or_absolute_paths(generated_dirs):
    for folder in generated_dirs.values():
        for name, data in tree(folder).items():
            text = data.decode()
            assert str(ROOT) not in text and "/tmp" not in text and "/home" not in text, name
            assert not re.search(r"\b20\d\d-\d\d-\d\d\b|\b\d\d:\d\d:\d\d\b", text), name


def test_every_file_has_provenance(generated_dirs, designs):
    texts = {}
    for name, folder in generated_dirs.items():
        sha = designs[name].airframe["sha256"]
        for _, out in RENDER_LIST:
            text = (folder / out).read_text()
            assert "hexagen 0.1.0" in text and "DO NOT EDIT" in text, out
            if out in AIRFRAME_INDEPENDENT:
                assert "sha256" not in text and texts.setdefault(out, text) == text, out  # one text for all
            else:
                assert f"sha256: {sha}" in text, out
        meta = json.loads((folder / "design.json").read_text())
        assert meta["airframe"]["sha256"] == sha and meta["version"] == "0.1.0"


def test_every_c_constant_is_in_design_json(generated_dirs):
    """Each gain literal in the C is the float32 rounding of a design.json number."""
    folder = generated_dirs["s550"]
    d = json.loads((folder / "design.json").read_text())
    c = (folder / "hexa_controller.c").read_text()
    for s in d["subsystems"]:
        for key in ("K", "L"):
            m = re.search(rf"HEXA_{key}_{s['name'].upper()}\[\d\] = {{ ([^}}]*) }}", c)
            got = [np.float32(float(v.rstrip("f"))) for v in m.group(1).split(", ")]
            assert got == [np.float32(v) for v in s[key]]


def test_c_float_literals():
    assert c_float(1.0) == "1.0f"
    assert c_float(0.0) == "0.0f" and c_float(-0.0) == "0.0f"
    assert c_float(9.81) == "9.81000042f"
    assert c_float(6e-5) == "5.99999985e-05f"
    rng = np.random.default_rng(0)
    for x in rng.standard_normal(2000) * 10.0 ** rng.integers(-30, 30, 2000):
        lit = c_float(x)
        assert re.fullmatch(r"-?\d+(\.\d+)?(e[+-]\d+)?f", lit) and ("." in lit or "e" in lit)
        assert np.float32(float(lit[:-1])) == np.float32(x)
    with pytest.raises(ValueError):
        c_float(float("nan"))


def test_no_double_in_generated_c(generated_dirs):
    for folder in generated_dirs.values():
        for p in folder.glob("*.[ch]"):
            text = p.read_text()
            assert not re.search(r"\bdouble\b|\bmalloc\b|\bcalloc\b|\bfree\b", text), p.name
            includes = set(re.findall(r"#include [<\"]([^>\"]+)[>\"]", text))
            assert includes <= {"math.h", "stdint.h", "stdbool.h", "stddef.h", "hexa_common.h",
                                "hexa_controller.h", "hexa_envelope.h", "hexa_mixer.h",
                                "hexa_px4.h"}, (p.name, includes)
            # every floating literal carries the f suffix (comments and strings removed)
            code = re.sub(r"/\*.*?\*/|//[^\n]*|\"[^\"\n]*\"", "", text, flags=re.S)
            for lit in re.findall(r"(?<![\w.])(\d+\.\d*(?:e[+-]?\d+)?|\d+e[+-]?\d+)(?![\w.])", code):
                pytest.fail(f"{p.name}: literal {lit} without f suffix")
            # no mutable file-scope state: every file-scope variable is const
            for line in text.splitlines():
                if re.match(r"(static\s+)?(float|uint8_t|int|bool)\s+\w+(\[.*\])?\s*=", line):
                    pytest.fail(f"{p.name}: mutable file-scope variable: {line}")


def test_write_tree_replaces_whole(tmp_path):
    out = tmp_path / "out"
    write_tree({"a.txt": "1", "sub/b.txt": "2"}, out)
    write_tree({"c.txt": "3"}, out)
    assert tree(out) == {"c.txt": b"3", MANIFEST: b"c.txt\n"}
    assert [p.name for p in tmp_path.iterdir()] == ["out"]  # no temporary folders left


def test_failed_generation_leaves_folder_untouched(tmp_path, designs, monkeypatch):
    out = tmp_path / "out"
    generate(designs["s550"], out)
    before = tree(out)
    import hexagen.codegen.render as r

    def broken(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(r.os, "rename", broken)
    with pytest.raises(OutputError, match=r"cannot be written \(disk full\)"):
        write_tree({"x": "y"}, out)
    assert tree(out) == before
    assert [p.name for p in tmp_path.iterdir()] == ["out"]


def test_bad_airframe_leaves_generated_untouched(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("old")
    bad = tmp_path / "bad.toml"
    bad.write_text((ROOT / "model/airframes/s550.toml").read_text().replace("gamma = 2.79", "gamma = 1e6"))
    r = subprocess.run([sys.executable, "-m", "hexagen", "generate", "--airframe", str(bad),
                        "--out", str(out)], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 2
    assert "controller.theta.gamma: must be < gamma_max" in r.stderr
    assert tree(out) == {"keep.txt": b"old"}


def _generate_cli(out, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "hexagen", "generate", "--airframe", "s550", "--out", str(out)],
                          cwd=cwd, capture_output=True, text=True)


def test_user_file_in_output_folder_is_never_removed(tmp_path):
    out = tmp_path / "out"
    assert _generate_cli(out).returncode == 0
    (out / "notes.txt").write_text("mine")
    before = tree(out)
    r = _generate_cli(out)
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert f"{out}: holds notes.txt, which hexagen did not write" in r.stderr
    assert tree(out) == before


def test_foreign_folder_without_manifest_is_refused(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.c").write_text("int x;")
    r = _generate_cli(out)
    assert r.returncode == 2 and "holds keep.c" in r.stderr
    assert tree(out) == {"keep.c": b"int x;"}


def test_empty_folder_and_own_output_are_replaced(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    assert _generate_cli(out).returncode == 0
    assert _generate_cli(out).returncode == 0  # its own output, named by the manifest
    assert sorted(tree(out)) == sorted([*(o for _, o in RENDER_LIST), "design.json", MANIFEST])


def test_current_folder_is_refused_in_one_line(tmp_path):
    r = _generate_cli(".", cwd=tmp_path)
    assert r.returncode == 2 and r.stderr.startswith("error: .: is the current folder") and "Traceback" not in r.stderr
    assert list(tmp_path.iterdir()) == []


def test_output_path_that_is_a_file_is_refused(tmp_path):
    f = tmp_path / "out"
    f.write_text("x")
    r = _generate_cli(f)
    assert r.returncode == 2 and "exists and is not a folder" in r.stderr and f.read_text() == "x"


def test_unwritable_parent_is_one_line(tmp_path):
    """A parent that is a file: mkdir fails with an OS error, reported in one line."""
    (tmp_path / "afile").write_text("x")
    r = _generate_cli(tmp_path / "afile" / "out")
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "cannot be written" in r.stderr, r.stderr
