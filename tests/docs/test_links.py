"""The README stays a front page, and every relative link in it and in docs/ resolves."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
# [text](target) and ![alt](target), and <img src="target">
LINK = re.compile(
    r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)|<img[^>]*\ssrc=\"([^\"]+)\""
)
FENCE = re.compile(r"^(```|~~~).*?^\1", re.M | re.S)


def _links(page: Path) -> list[str]:
    text = FENCE.sub("", page.read_text(encoding="utf-8"))
    text = re.sub(r"`[^`\n]*`", "", text)  # inline code is not a link
    return [a or b for a, b in LINK.findall(text)]


def test_readme_is_a_front_page():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert len(text) < 15_000, f"README.md has {len(text)} characters; move detail into docs/"


def test_readme_keeps_the_two_commands():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split("## Two commands", 1)[1].split("\n## ", 1)[0]
    assert (
        "    pip install torch==2.13.0 && pip install -e '.[torch,fast]' && camval validate dgauss.50mm\n"
        in section
    )
    assert (
        "    pip install torch==2.13.0 && pip install -e '.[torch,fast,dev,catalogs,lensfun]' && python -m pytest\n"
        in section
    )
    # both lanes and the planted-bug check, and that CI runs them
    assert "`python -m pytest -m slow`" in section
    assert "`python tools/mutation_check.py`" in section
    assert "CI (`.ci/run`) runs" in section


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_resolve(page):
    missing = []
    for target in _links(page):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target) or target.startswith("#"):
            continue  # a URL (https:, mailto:) or an anchor on the same page
        path = target.split("#", 1)[0].split("?", 1)[0]
        resolved = (ROOT if path.startswith("/") else page.parent) / path.lstrip("/")
        if not resolved.exists():
            missing.append(target)
    assert not missing, f"{page.relative_to(ROOT)}: links to missing files: {missing}"


def test_gallery_images_are_small():
    images = sorted((ROOT / "docs" / "images").glob("*.png"))
    assert images, "docs/images/ holds no PNG: run python tools/make_gallery.py"
    sizes = {p.name: p.stat().st_size for p in images}
    big = {k: v for k, v in sizes.items() if v > 150 * 1024}
    assert not big, f"images over 150 KB: {big}"
    assert sum(sizes.values()) < 1.5 * 1024 * 1024
