"""The Python examples in the README and docs/api.md run as written."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", ROOT / "docs" / "api.md"]


def _python_blocks(path: Path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", path.read_text(), flags=re.S)


def test_pages_have_examples():
    assert all(_python_blocks(page) for page in PAGES)


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_examples_run(page, capsys):
    for block in _python_blocks(page):
        exec(compile(block, str(page), "exec"), {"__name__": "__docs__"})
    assert capsys.readouterr().out.strip()  # the examples print their results
