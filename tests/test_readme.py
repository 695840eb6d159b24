"""The README's Python quick start runs as written (on the shipped data excerpts)."""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_readme_python_quick_start_runs(capsys):
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert blocks, "README.md: expected a ```python quick-start block"
    cwd = os.getcwd()
    os.chdir(ROOT)  # the quick start names files relative to the repository
    try:
        exec(compile(blocks[0], "README.md", "exec"), {"__name__": "readme"})
    finally:
        os.chdir(cwd)
    out = capsys.readouterr().out
    assert "SoC estimate" in out and "nrmse" in out
