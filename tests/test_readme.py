"""The Python examples of the README and of the guide pages run as written."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
PAGES = [README, *sorted((ROOT / "docs" / "guide").glob("*.md"))]


def _blocks(page: Path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", page.read_text(), flags=re.DOTALL)


EXAMPLES = [
    pytest.param(page, block, id=f"{page.stem}-{index}")
    for page in PAGES
    for index, block in enumerate(_blocks(page))
]


def test_readme_has_python_examples():
    assert _blocks(README), "README.md lost its usage example"


@pytest.mark.parametrize(("page", "block"), EXAMPLES)
def test_example_runs(page, block, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # what an example writes (a GIF, a run) lands there
    exec(compile(block, str(page), "exec"), {})
    if page == README:
        assert capsys.readouterr().out.strip()
