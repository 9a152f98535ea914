"""MkDocs hooks of the documentation site (mkdocs.yml ``hooks:``): the home page is README.md.

The README is the one source of the project's front page; the site shows it as its home page
instead of keeping a second copy. Its links into docs/ are made relative to the site
(``docs/usage.md`` -> ``usage.md``, ``docs/images/...`` -> ``images/...``), and a link to a file
outside docs/ (``tools/readme_images.py``) points to the repository's file as text.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"


def readme_for_site(text: str) -> str:
    """The README's text with its ``docs/`` links made relative to the site's docs folder."""
    return re.sub(r"\]\(docs/", "](", text)


def on_page_read_source(page: Any, config: Any) -> str | None:
    """The README's text in place of docs/index.md's (the home page)."""
    if page.file.src_uri == "index.md":
        return readme_for_site(README.read_text(encoding="utf-8"))
    return None
