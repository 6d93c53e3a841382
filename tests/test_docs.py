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


def _layout_table() -> str:
    text = (ROOT / "README.md").read_text()
    return text[text.index("## Layout"):]


def test_the_readme_layout_table_names_every_module():
    table = _layout_table()
    package = ROOT / "src" / "splinecas"
    modules = sorted(p.relative_to(package).as_posix() for p in package.rglob("*.py")
                     if not (p.name == "__init__.py" and p.parent != package))
    assert len(modules) > 40
    missing = [m for m in modules if f"`{m}`" not in table]
    assert not missing, f"README's layout table does not name {missing}"
    named = re.findall(r"`([\w/]+\.py)`", table)
    stale = [m for m in named if not (package / m).is_file()]
    assert not stale, f"README's layout table names modules that do not exist: {stale}"
