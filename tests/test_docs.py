"""Citations stay inside the project: every "erratum N" names an item of docs/design.md's
numbered list, and nothing cites a file outside the repository."""

import re
import subprocess

from conftest import ROOT

DESIGN = ROOT / "docs" / "design.md"
TEXT_SUFFIXES = {".py", ".j2", ".toml", ".md", ".c", ".h", ".txt", ".cfg", ""}


def _tracked_text_files():
    out = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    for rel in out.splitlines():
        p = ROOT / rel
        if p.suffix in TEXT_SUFFIXES and p.is_file() and not rel.startswith("generated/design.json"):
            yield rel, p.read_text(encoding="utf-8", errors="replace")


def defined_errata() -> set[int]:
    """Numbers of the items of section 4 ("Reading the paper: corrections") of docs/design.md."""
    text = DESIGN.read_text(encoding="utf-8")
    section = text.split("## 4.", 1)[1].split("\n## ", 1)[0]
    return {int(n) for n in re.findall(r"^(\d+)\. \*\*", section, flags=re.M)}


def test_design_notes_define_the_errata():
    assert defined_errata() == set(range(1, 12))


def test_every_erratum_cited_is_defined():
    defined = defined_errata()
    cited = []
    for rel, text in _tracked_text_files():
        if rel == "docs/design.md" or rel == "tests/test_docs.py":
            continue
        for m in re.finditer(r"errat(?:um|a)((?:\s*(?:\d+|,|and))+)", text, flags=re.I):
            for n in re.findall(r"\d+", m.group(1)):
                cited.append((rel, int(n)))
    assert cited, "the code cites the corrections; the pattern must find them"
    bad = [(rel, n) for rel, n in cited if n not in defined]
    assert not bad, bad


def test_nothing_cites_a_file_outside_the_project():
    """Only CI's script may use the workplace's shared folder (it unpacks PX4's snapshot from there
    when it exists); nothing else names a file outside the project."""
    bad = []
    for rel, text in _tracked_text_files():
        if rel == "tests/test_docs.py":
            continue
        for pat in (r"(?<!docs/)\bDESIGN\.md", r"\.\./shared", r"/work/", r"STYLE\.md"):
            if pat == r"\.\./shared" and rel.startswith(".ci/"):
                continue
            if re.search(pat, text):
                bad.append((rel, pat))
    assert not bad, bad
