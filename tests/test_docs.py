"""The repository stands alone (docs/design.md, "Style"): its code, docs, help texts and shipped data point
nowhere outside it and name no issue tracker, and every ``docs/<file>.md, "Section"`` they cite exists.

Scanned: every text file under src/ (code, the shipped data), docs/, benchmarks/, README.md and the Makefile.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
SUFFIXES = {".py", ".md", ".txt", ".json", ".toml", ".js", ".html", ".css", ""}

#: Files other work owns that still carry old references; each entry names why it is still here and fails
#: ``test_known_stale_files_still_need_their_entry`` once the file is clean (then delete the entry).
KNOWN_STALE: dict[str, str] = {}

#: A folder outside the repository (the design documents once lived beside it, never in it).
OUTSIDE = re.compile(r"\.\./shared\b|(?<![\w.-])shared/(?:spec|reference|paper|design)")
#: Those documents' old names: a citation must name docs/<file>.md.
OLD_DOCUMENT = re.compile(
    r"(?<![\w/.-])(?:\.\./)?(?:spec|reference|paper)/[\w.-]+\.(?:md|json|tex)\b|(?<![\w/.-])design\.md\b"
)
#: An issue tracker's number or title: nobody who clones or installs the package has that tracker.
ISSUE = re.compile(r"\bissues?\s*(?:#\s*\d+|\d+|\"|:\s*\")", re.IGNORECASE)
#: ``docs/<file>.md`` and the quoted section names right after it: ``docs/cpfa.md, "GA"``,
#: ``docs/reference-mechanics.md ("Motion", "Cadence")``, ``... section 'Measured behaviour'``.
_SEP = r"(?:\s|[,(]|#:?|\band\b|\bsection\b)*"
_QUOTED = r"(?:\"[^\"\n]+\"|'[^'\n]+')"
CITATION = re.compile(rf"docs/([\w-]+)\.md(?P<sections>(?:{_SEP}{_QUOTED})*)")
#: A relative link between the documents: ``[cpfa.md](cpfa.md)``.
LINK = re.compile(r"\]\(([\w-]+\.md)\)")


def scanned_files() -> list[Path]:
    paths = [ROOT / "README.md", ROOT / "Makefile"]
    for folder in ("src", "docs", "benchmarks"):
        paths += (p for p in (ROOT / folder).rglob("*") if p.is_file() and p.suffix in SUFFIXES)
    # build outputs (an editable install's egg-info copies an old README) are not the repository's text
    built = ("__pycache__", "build", "dist")
    return sorted(
        p
        for p in paths
        if p.exists() and not any(part in built or part.endswith(".egg-info") for part in p.parts)
    )


def relative(path: Path) -> str:
    return path.relative_to(ROOT).as_posix()


def headings(name: str) -> set[str]:
    text = (DOCS / f"{name}.md").read_text(encoding="utf-8")
    return {m.group(1).strip() for m in re.finditer(r"^#{1,6}\s+(.+?)\s*$", text, re.MULTILINE)}


def citations(text: str) -> list[tuple[str, list[str]]]:
    """Every ``docs/<name>.md`` in ``text`` with the section names quoted right after it."""
    return [
        (m.group(1), [q[1:-1] for q in re.findall(_QUOTED, m.group("sections"))])
        for m in CITATION.finditer(text)
    ]


def problems(path: Path) -> list[str]:
    """What is wrong with the references in ``path``: outside the repository, issue numbers, old document
    names, citations of documents or sections that do not exist."""
    text = path.read_text(encoding="utf-8", errors="replace")
    found: list[str] = []
    for number, line in enumerate(text.splitlines(), 1):
        for pattern, what in ((OUTSIDE, "outside the repository"), (ISSUE, "issue tracker")):
            found += [f"{relative(path)}:{number}: {what}: {m.group(0)!r}" for m in pattern.finditer(line)]
        if path.parent != DOCS:  # the documents link each other by bare name
            found += [
                f"{relative(path)}:{number}: not a docs/ file: {m.group(0)!r}"
                for m in OLD_DOCUMENT.finditer(line)
            ]
    for name, sections in citations(text):
        if not (DOCS / f"{name}.md").exists():
            found.append(f"{relative(path)}: cites docs/{name}.md, which does not exist")
            continue
        found += [
            f"{relative(path)}: cites docs/{name}.md, {section!r}: no such heading"
            for section in sections
            if section not in headings(name)
        ]
    if path.parent == DOCS:
        found += [
            f"{relative(path)}: links {link}, which does not exist"
            for link in LINK.findall(text)
            if not (DOCS / link).exists()
        ]
    return found


def test_the_documents_exist():
    for name in ("design", "cpfa", "reference-mechanics", "llm-foraging", "data"):
        assert (DOCS / f"{name}.md").is_file(), name


def test_references_stay_inside_the_repository():
    found = [p for path in scanned_files() if relative(path) not in KNOWN_STALE for p in problems(path)]
    assert found == []


def test_known_stale_files_still_need_their_entry():
    clean = [name for name in KNOWN_STALE if (ROOT / name).exists() and not problems(ROOT / name)]
    gone = [name for name in KNOWN_STALE if not (ROOT / name).exists()]
    assert clean + gone == [], "these files are clean now (or gone): delete them from KNOWN_STALE"


def test_every_shipped_data_file_has_its_provenance():
    data = ROOT / "src" / "llmforage" / "data"
    documented = headings("data")
    for path in data.rglob("*"):
        if path.is_file() and path.name != "README.txt" and "__pycache__" not in path.parts:
            name = path.relative_to(data).as_posix()
            # a folder of many files (ga_cpfa_per_config/) has one section, headed by the folder's name
            folders = {f"{p.as_posix()}/" for p in path.relative_to(data).parents if p.as_posix() != "."}
            assert any(name in heading or folders & set(heading.split()) for heading in documented), (
                f"docs/data.md has no section on {name}"
            )


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ('see ../shared/spec/cpfa.md "GA"', "outside the repository"),
        ("the curve of issue 11", "issue tracker"),
        ('(issue "The paper\'s experiment in one command")', "issue tracker"),
        ("issue #4", "issue tracker"),
        ('spec/cpfa.md "GA"', "not a docs/ file"),
        ('(design.md, "Layers")', "not a docs/ file"),
        ('docs/cpfa.md, "No such section"', "no such heading"),
        ('docs/nothing.md, "Layers"', "does not exist"),
        ('docs/design.md, "Layers" and\n#: "Nowhere"', "no such heading"),
        ("docs/reference-mechanics.md, section 'Nowhere'", "no such heading"),
    ],
)
def test_the_checks_catch_each_kind(tmp_path, monkeypatch, text, expected):
    monkeypatch.setattr(f"{__name__}.ROOT", tmp_path)
    (tmp_path / "docs").mkdir()
    for doc in DOCS.glob("*.md"):
        (tmp_path / "docs" / doc.name).write_text(doc.read_text(encoding="utf-8"))
    monkeypatch.setattr(f"{__name__}.DOCS", tmp_path / "docs")
    path = tmp_path / "module.py"
    path.write_text(f'"""{text}"""\n')
    found = problems(path)
    assert len(found) == 1 and expected in found[0], found


def test_good_citations_pass(tmp_path, monkeypatch):
    monkeypatch.setattr(f"{__name__}.ROOT", tmp_path)
    path = tmp_path / "module.py"
    path.write_text(
        '"""docs/cpfa.md, "State machine", "Pickup" and "Next trip"; docs/reference-mechanics.md\n'
        '("Contacts between robots"); docs/design.md, "Style": evosax; docs/llm-foraging.md end to end;\n'
        'or issue the next step; docs/reference-mechanics.md, section \'Measured behaviour\'."""\n'
    )
    assert problems(path) == []
    assert citations(path.read_text())[0] == ("cpfa", ["State machine", "Pickup", "Next trip"])


def test_every_shipped_data_file_is_in_the_repository():
    """A data file that .gitignore hides exists in the checkout that made it and nowhere else (a clone, a
    wheel built from one): every file under src/llmforage/data is tracked."""
    import subprocess

    if not (ROOT / ".git").exists():
        pytest.fail("not a git checkout: this test reads `git ls-files`")
    data = ROOT / "src" / "llmforage" / "data"
    listed = subprocess.run(
        ["git", "ls-files", "--", "src/llmforage/data"], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout.split()
    on_disk = {
        p.relative_to(ROOT).as_posix()
        for p in data.rglob("*")
        if p.is_file() and "__pycache__" not in p.parts
    }
    assert sorted(on_disk - set(listed)) == []
