"""The README's Python blocks run as written: in order, in one namespace (each block may
use what the earlier ones defined)."""

from __future__ import annotations

import re
import textwrap
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[2] / "README.md"
# A fenced block opened by ```python (possibly indented, inside a list item) up to its closing fence.
FENCE = re.compile(r"^([ \t]*)```python[^\n]*\n(.*?)^\1```[ \t]*$", re.S | re.M)


def python_blocks(text: str) -> list[str]:
    """The source of every ```python block of ``text``, dedented, in order."""
    return [textwrap.dedent(body) for _, body in FENCE.findall(text)]


def test_python_blocks_are_found():
    text = README.read_text(encoding="utf-8")
    blocks = python_blocks(text)
    assert len(blocks) == text.count("```python")
    for i, block in enumerate(blocks, 1):
        compile(block, f"README.md, python block {i}", "exec")  # syntax only


@pytest.mark.slow
def test_python_blocks_run_in_order(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # whatever a block writes stays out of the repository
    namespace: dict = {"__name__": "__readme__"}
    for i, block in enumerate(python_blocks(README.read_text(encoding="utf-8")), 1):
        exec(compile(block, f"README.md, python block {i}", "exec"), namespace)
