"""The README's code blocks run as written.

Every ```python block of README.md runs, in the order written, each in a fresh namespace (a
block must not lean on names another block defined: a reader may copy any one of them). An
HTML comment on the line just before a block's opening fence changes how it runs:

- `<!-- readme-test: subprocess ... -->` runs it in a fresh Python process, for a block that
  must configure JAX before JAX starts (the multi-core one);
- `<!-- readme-test: skip ... -->` does not run it (say why after "skip").

The exact replacements in SMALL make the blocks' sizes small; each must match the README, so
that a changed README fails here instead of quietly running at full size.
"""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"

# What a reader runs -> what the test runs: the same code at a size the suite can afford
# (8 anchors: the solver the command-line and plot tests compile too).
SMALL = {"num_anchors=256": "num_anchors=8"}

_FENCE = re.compile(r"^```python\s*$")
_MARKER = re.compile(r"^<!--\s*readme-test:\s*(\w+)")
_MODES = ("run", "subprocess", "skip")


def _blocks(text: str) -> list[tuple[int, str, str]]:
    """(line number, mode, code) of each ```python block of `text`."""
    lines = text.splitlines()
    blocks = []
    i = 0
    while i < len(lines):
        if _FENCE.match(lines[i]):
            start = i + 1
            marker = _MARKER.match(lines[i - 1]) if i > 0 else None
            mode = marker.group(1) if marker else "run"
            if mode not in _MODES:
                raise ValueError(f"README.md:{i}: unknown readme-test marker {mode!r}")
            end = start
            while end < len(lines) and lines[end].rstrip() != "```":
                end += 1
            if end == len(lines):
                raise ValueError(f"README.md:{start}: the ```python block is never closed")
            blocks.append((start, mode, "\n".join(lines[start:end]) + "\n"))
            i = end
        i += 1
    return blocks


def _small(code: str) -> str:
    for full, small in SMALL.items():
        code = code.replace(full, small)
    return code


BLOCKS = _blocks(README.read_text(encoding="utf-8"))


def test_readme_has_blocks_and_small_settings_match():
    assert len(BLOCKS) >= 3
    assert any(mode == "subprocess" for _, mode, _ in BLOCKS)
    code = "".join(block for _, _, block in BLOCKS)
    for full in SMALL:
        assert full in code, f"SMALL's {full!r} is no longer in README.md's code blocks"


def test_markers_are_read():
    text = "a\n<!-- readme-test: skip (why) -->\n```python\nx = 1\n```\n```python\ny = 2\n```\n"
    assert _blocks(text) == [(3, "skip", "x = 1\n"), (6, "run", "y = 2\n")]
    with pytest.raises(ValueError, match="unknown readme-test marker"):
        _blocks("<!-- readme-test: sometimes -->\n```python\nx = 1\n```\n")
    with pytest.raises(ValueError, match="never closed"):
        _blocks("```python\nx = 1\n")


@pytest.mark.parametrize(
    "line, mode, code", BLOCKS, ids=[f"line{line}-{mode}" for line, mode, _ in BLOCKS]
)
def test_readme_block_runs(line, mode, code):
    code = _small(code)
    if mode == "skip":
        pytest.skip(f"README.md:{line} is marked readme-test: skip")
    if mode == "run":
        exec(compile(code, f"README.md:{line}", "exec"), {"__name__": f"readme_line{line}"})
        return
    done = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=300,
        env=os.environ.copy(),
    )
    assert done.returncode == 0, f"README.md:{line} failed:\n{done.stdout}\n{done.stderr}"
    if "jax_num_cpu_devices" in code:
        # The block asks for one JAX device per core and says how many it got.
        assert done.stdout.startswith(f"{os.cpu_count()} devices:"), done.stdout
