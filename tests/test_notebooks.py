"""Every notebook in notebooks/ runs from top to bottom without an error.

The notebooks read ``LWR_SAFETY_NOTEBOOK_DURATION`` (s) for the simulated
time; the tests set a short one. DeprecationWarnings raised by lwr_safety or
pydrake are errors inside the kernel too.
"""

import os
import sys
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

pytestmark = pytest.mark.integration

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))
DURATION = "0.45"  # s: through the first impact of the paper's scenarios (t = 0.263 s)

WARNINGS_AS_ERRORS = (
    "import warnings\n"
    "for _module in ('lwr_safety', 'pydrake'):\n"
    "    warnings.filterwarnings(\n"
    "        'error', category=DeprecationWarning, module=_module)\n"
)


def test_there_is_an_overview_and_one_notebook_per_test():
    names = [p.name for p in NOTEBOOKS]
    assert names == [
        "00_overview.ipynb",
        "01_no_relaxation.ipynb",
        "02_orientation_relaxation.ipynb",
        "03_task_abort.ipynb",
        "04_beyond_the_paper.ipynb",
        "05_real_robot_detection.ipynb",
        "06_contact_isolation.ipynb",
    ]


def test_notebooks_are_stored_without_outputs():
    for path in NOTEBOOKS:
        book = nbformat.read(path, as_version=4)
        for cell in book.cells:
            if cell.cell_type == "code":
                assert cell.outputs == [] and cell.execution_count is None, path.name


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs(path, tmp_path, monkeypatch):
    monkeypatch.setenv("LWR_SAFETY_NOTEBOOK_DURATION", DURATION)
    # The kernel must be this interpreter: ipykernel's "python3" spec runs
    # "python", which jupyter_client replaces by sys.executable; the PATH is
    # a second guard. A fresh venv needs no registered kernel.
    monkeypatch.setenv(
        "PATH", str(Path(sys.executable).parent) + os.pathsep + os.environ["PATH"]
    )
    book = nbformat.read(path, as_version=4)
    book.cells.insert(0, nbformat.v4.new_code_cell(WARNINGS_AS_ERRORS))
    book.cells.insert(1, nbformat.v4.new_code_cell("import sys\nprint(sys.executable)"))
    client = NotebookClient(
        book,
        timeout=600,
        kernel_name="python3",
        resources={"metadata": {"path": str(tmp_path)}},
    )
    client.execute()  # raises CellExecutionError naming the failing cell
    kernel_python = book.cells[1].outputs[0]["text"].strip()
    assert Path(kernel_python).resolve() == Path(sys.executable).resolve()
    errors = [
        output
        for cell in book.cells
        if cell.cell_type == "code"
        for output in cell.outputs
        if output.output_type == "error"
    ]
    assert errors == []
    images = sum(
        "image/png" in output.get("data", {})
        for cell in book.cells
        if cell.cell_type == "code"
        for output in cell.outputs
    )
    assert images >= 3, f"{path.name}: the figures were not displayed"
