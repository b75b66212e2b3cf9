"""docs/spec.md is the specification the code cites by section ("§N").

Two checks:

1. every section number cited in the package (``leap/``, all ``.py`` files), in ``docs/`` (every
   text file except ``docs/spec.md`` itself) and in ``tools/`` has a heading ``## §N `` in
   docs/spec.md, so no citation dangles;
2. every relative link of docs/spec.md points at a file that exists.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SPEC = ROOT / "docs" / "spec.md"

SECTION_SIGN = "\u00a7"  # spelled out so this file cites no section itself
CITATION = re.compile(SECTION_SIGN + r"([0-9]+)")
HEADING = re.compile(r"^## " + SECTION_SIGN + r"([0-9]+) ", re.MULTILINE)
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")


def _text(path: Path) -> str | None:
    """The file's text, or None for a binary file (compressed results, images)."""
    try:
        return path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        return None


def _cited_files() -> list[Path]:
    files = sorted((ROOT / "leap").rglob("*.py"))
    for folder in ("docs", "tools"):
        files += sorted(p for p in (ROOT / folder).rglob("*") if p.is_file() and p != SPEC)
    return files


def _citations() -> dict[int, list[str]]:
    """Section number -> the files that cite it."""
    cited: dict[int, list[str]] = {}
    for path in _cited_files():
        text = _text(path)
        if text is None:
            continue
        for n in sorted({int(m) for m in CITATION.findall(text)}):
            cited.setdefault(n, []).append(str(path.relative_to(ROOT)))
    return cited


def _headings() -> set[int]:
    return {int(n) for n in HEADING.findall(SPEC.read_text(encoding="utf-8"))}


def test_spec_exists_with_numbered_sections() -> None:
    assert SPEC.is_file(), "docs/spec.md is missing"
    headings = _headings()
    assert headings, "docs/spec.md has no '## §N Title' headings"
    # Headings are unique: one section per number.
    numbers = [int(n) for n in HEADING.findall(SPEC.read_text(encoding="utf-8"))]
    assert len(numbers) == len(set(numbers)), f"duplicate section headings in docs/spec.md: {numbers}"


def test_the_scan_finds_citations() -> None:
    # Not vacuous: the package cites sections in many places.
    cited = _citations()
    assert len(cited) >= 10, cited.keys()
    assert any(f.startswith("leap/") for files in cited.values() for f in files)
    assert any(f.startswith("docs/") for files in cited.values() for f in files)


def test_every_cited_section_has_a_heading() -> None:
    headings = _headings()
    missing = {n: files for n, files in _citations().items() if n not in headings}
    assert not missing, "sections cited but missing from docs/spec.md: " + "; ".join(
        f"{SECTION_SIGN}{n} in {', '.join(files[:5])}" + (" …" if len(files) > 5 else "")
        for n, files in sorted(missing.items())
    )


def _relative_links() -> list[str]:
    links = []
    for target in LINK.findall(SPEC.read_text(encoding="utf-8")):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target, re.IGNORECASE) or target.startswith("#"):
            continue  # URLs, mailto:, and anchors within the page
        links.append(target)
    return links


def test_spec_links_to_the_docs() -> None:
    assert len(_relative_links()) >= 10


@pytest.mark.parametrize("target", sorted(set(_relative_links())) if SPEC.is_file() else [])
def test_relative_link_exists(target: str) -> None:
    path = (SPEC.parent / target.split("#", 1)[0]).resolve()
    assert path.exists(), f"docs/spec.md links to {target}, which does not exist"
