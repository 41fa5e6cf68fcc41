"""Execute every notebook in ``notebooks/`` top to bottom (nbclient); any cell error fails the test.

The kernel is ipykernel's "python3" kernelspec, which jupyter_client starts with the interpreter of this test
session (``sys.executable``), so a fresh venv in CI needs no separately
registered kernel. Notebooks are stored without outputs and are not modified here.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))
#: per-cell timeout [s]; the notebooks use small settings, this only catches hangs
CELL_TIMEOUT = 600


def test_there_are_three_notebooks() -> None:
    assert [p.stem[:2] for p in NOTEBOOKS] == ["01", "02", "03"]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_is_saved_without_outputs(path: Path) -> None:
    nb = nbformat.read(path, as_version=4)
    dirty = [i for i, c in enumerate(nb.cells) if c.cell_type == "code" and (c.outputs or c.execution_count)]
    assert not dirty, f"{path.name}: cells {dirty} carry outputs; save the notebook cleared"


def test_python3_kernel_is_this_interpreter() -> None:
    """ipykernel's "python3" kernelspec starts ``python``, which jupyter_client replaces by ``sys.executable``."""
    from jupyter_client.kernelspec import KernelSpecManager

    spec = KernelSpecManager().get_kernel_spec("python3")
    assert spec.argv[0] in ("python", "python3", sys.executable), spec.argv


def _client(nb, cwd: Path) -> nbclient.NotebookClient:
    return nbclient.NotebookClient(nb, kernel_name="python3", timeout=CELL_TIMEOUT,
                                   resources={"metadata": {"path": str(cwd)}})


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_runs_top_to_bottom(path: Path, tmp_path: Path) -> None:
    nb = nbformat.read(path, as_version=4)
    t0 = time.perf_counter()
    try:
        _client(nb, tmp_path).execute()
    except nbclient.exceptions.CellExecutionError as err:
        pytest.fail(f"{path.name}: a cell failed\n{err}")
    print(f"{path.name}: {time.perf_counter() - t0:.1f} s")
