"""The notebooks run top to bottom (executed, with small settings) and are stored clean;
executed, they show their figures as images and print no warnings."""

import re
from pathlib import Path

import nbclient
import nbformat  # in the test extra: a missing one is an error, not a skip
import pytest

from .helpers import EXAMPLE3_PROGRAMS, ORBITAL_PROGRAMS

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))

# Small settings: every notebook reads these, so the suite runs them in seconds per cell.
SMALL = {
    "DOCKHOMOTOPY_NOTEBOOK_ANCHORS": "8",
    "DOCKHOMOTOPY_NOTEBOOK_BETAS": "3",
    "DOCKHOMOTOPY_NOTEBOOK_FRAMES": "4",
    "DOCKHOMOTOPY_NOTEBOOK_OMEGAS": "2",
}

# A cell that draws: a figure of dockhomotopy.plot, of pyplot, or an image shown.
DRAWS = re.compile(
    r"dhplot\.(robot_snapshots|zero_curve|solution_histogram|sweep_plot)\(|plt\.subplots\("
    r"|\bImage\(|\bdisplay\("
)


def _images(cell) -> int:
    return sum(any(key.startswith("image/") for key in out.get("data", {})) for out in cell.outputs)


def test_there_are_notebooks():
    names = {p.name for p in NOTEBOOKS}
    assert {
        "01_quickstart.ipynb",
        "02_probability_one.ipynb",
        "03_beta_sweep.ipynb",
        "04_soft_docking.ipynb",
        "05_orbital_targets.ipynb",
        "06_soft_docking_accelerations.ipynb",
    } <= names


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_stored_without_outputs(path):
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    for i, cell in enumerate(nb.cells):
        if cell.cell_type == "code":
            assert cell.outputs == [], f"{path.name}: cell {i} has stored outputs"
            assert cell.execution_count is None, f"{path.name}: cell {i} has an execution count"


def _runs(path):
    # Notebook 04 tracks Example 3 as `reproduce --quick --anchors 8` does: in that group.
    if path.name == "04_soft_docking.ipynb":
        return pytest.param(path, marks=pytest.mark.xdist_group(EXAMPLE3_PROGRAMS))
    # Notebook 05 solves the orbital and free-floating examples as tests/test_orbital.py
    # and tests/test_free_floating.py do.
    if path.name == "05_orbital_targets.ipynb":
        return pytest.param(path, marks=pytest.mark.xdist_group(ORBITAL_PROGRAMS))
    return path


@pytest.mark.slow
@pytest.mark.parametrize("path", [_runs(p) for p in NOTEBOOKS], ids=lambda p: p.stem)
def test_notebook_runs(path, monkeypatch):
    for key, value in SMALL.items():
        monkeypatch.setenv(key, value)
    # The kernel's own default backend (inline), as a user's fresh kernel has it.
    monkeypatch.delenv("MPLBACKEND", raising=False)
    nb = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(
        nb,
        kernel_name="python3",
        timeout=600,
        resources={"metadata": {"path": str(path.parent)}},
    )
    # Raises CellExecutionError, with the failing cell and traceback, on any error.
    client.execute()
    errors = [
        out
        for cell in nb.cells
        if cell.cell_type == "code"
        for out in cell.outputs
        if out.output_type == "error"
    ]
    assert not errors
    ran = [c for c in nb.cells if c.cell_type == "code"]
    assert all(c.execution_count is not None for c in ran)
    for i, cell in enumerate(nb.cells):
        if cell.cell_type != "code":
            continue
        # What issue 15 saw: a figure shown as "<Figure size 700x450 with 2 Axes>" only.
        for out in cell.outputs:
            data = out.get("data", {})
            if data.get("text/plain", "").startswith("<Figure"):
                assert "image/png" in data, f"{path.name}: cell {i} shows a figure as text"
        if DRAWS.search(cell.source):
            assert _images(cell) >= 1, f"{path.name}: cell {i} draws but shows no image"
        for out in cell.outputs:
            if out.output_type == "stream" and out.name == "stderr":
                assert "Warning" not in out.text, f"{path.name}: cell {i}: {out.text}"
    assert sum(_images(c) for c in ran) >= 2, f"{path.name} shows fewer than 2 images"
