"""The documentation speaks to users: no page refers to the project's own history."""

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
HISTORY = re.compile(
    r"\bissues? #?\d+|\bSPEC\b|\bspeed2\b|\bmerg(e|ed|ing)\b (main|the)|\bthis branch\b"
)


def test_no_page_refers_to_issue_numbers_the_spec_or_merges():
    found = [
        f"{page.relative_to(ROOT)}:{n}: {line.strip()}"
        for page in PAGES
        for n, line in enumerate(page.read_text().splitlines(), 1)
        if HISTORY.search(line)
    ]
    assert not found, "pages that refer to the project's history:\n" + "\n".join(found)


def test_no_docstring_refers_to_them_either():
    """The API reference is built from the package's docstrings."""
    found = []
    for source in sorted((ROOT / "toolbox").rglob("*.py")):
        for node in ast.walk(ast.parse(source.read_text())):
            if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
                doc = ast.get_docstring(node) or ""
                found += [
                    f"{source.relative_to(ROOT)}:{getattr(node, 'name', '<module>')}: {line}"
                    for line in doc.splitlines()
                    if HISTORY.search(line)
                ]
    assert not found, "docstrings that refer to the project's history:\n" + "\n".join(found)


def test_the_pattern_finds_what_it_is_for():
    for line in ("see issue 12", "(SPEC A4)", "after merging main", "on this branch"):
        assert HISTORY.search(line), line
    assert not HISTORY.search("locked and merged into the body; the tree branches")


def test_every_page_is_in_the_site_navigation():
    nav = (ROOT / "mkdocs.yml").read_text()
    pages = {p.relative_to(ROOT / "docs").as_posix() for p in (ROOT / "docs").rglob("*.md")}
    pages -= {p for p in pages if p.startswith("figures/")}  # generated tables
    missing = sorted(p for p in pages if f": {p}\n" not in nav)
    assert not missing, f"not in mkdocs.yml's nav: {missing}"
