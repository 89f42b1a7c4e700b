"""The exploration notebook (``notebooks/explore.ipynb``) is a test (Warp's ``test_examples.py``).

It runs headless with nbclient on the CPU, in a kernel of this interpreter (ipykernel's
``python3`` kernel: jupyter_client starts it with ``sys.executable``), and its cells assert the
physical outcome of each plan themselves; here we check that no cell raised, that the outputs a
reader relies on are there, and that the committed file carries no outputs.

The kernel inherits this process's environment, so ``WARP_CACHE_PATH`` (compiled kernels) and
``ASMWARP_CACHE_DIR`` (SDF grids, a temporary folder) come from ``conftest.py``; ``TMPDIR``
points the notebook's output folder into pytest's temporary folder.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOK = Path(__file__).resolve().parent.parent / "notebooks" / "explore.ipynb"
KERNEL = "python3"
"""ipykernel's kernel spec; installed in the environment's ``share/jupyter/kernels``."""
CELL_TIMEOUT_S = 900
"""Per-cell limit [s]: generous, because a cold Warp kernel cache compiles on first use; the
whole notebook runs in well under a minute on two CPU cores with a warm cache."""
PREFIX_MARK = "kernel sys.prefix: "
"""Printed by a cell appended to the executed copy, to tell which environment ran it."""


def _cells(nb, tag: str) -> list:
    cells = [c for c in nb.cells if tag in c.get("metadata", {}).get("tags", [])]
    assert cells, f"no cell tagged {tag!r} in {NOTEBOOK.name}"
    return cells


def _stdout(cell) -> str:
    return "".join(o.get("text", "") for o in cell.outputs if o.output_type == "stream" and o.name == "stdout")


def _mime(cell, mime: str) -> list[str]:
    return [o.data[mime] for o in cell.outputs if o.output_type in ("display_data", "execute_result") and mime in o.data]


@pytest.fixture(scope="module")
def executed(tmp_path_factory: pytest.TempPathFactory):
    """The notebook executed once, with a cell appended that prints the kernel's sys.prefix."""
    nb = nbformat.read(NOTEBOOK, as_version=4)
    nb.cells.append(nbformat.v4.new_code_cell(f"import sys\nprint({PREFIX_MARK!r} + sys.prefix)"))
    work = tmp_path_factory.mktemp("notebook")
    env = {**os.environ, "TMPDIR": str(work)}
    client = NotebookClient(nb, kernel_name=KERNEL, timeout=CELL_TIMEOUT_S, resources={"metadata": {"path": str(work)}})
    client.execute(env=env)  # raises CellExecutionError naming the cell when one fails
    return nb


def test_committed_notebook_is_stripped():
    nb = nbformat.read(NOTEBOOK, as_version=4)
    nbformat.validate(nb)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code
    for k, cell in enumerate(code):
        assert cell.outputs == [] and cell.execution_count is None, f"code cell {k} has stored outputs"


def test_notebook_runs_in_this_environment(executed):
    printed = _stdout(executed.cells[-1])
    assert printed.startswith(PREFIX_MARK), printed
    assert Path(printed[len(PREFIX_MARK):].strip()).resolve() == Path(sys.prefix).resolve()
    for cell in executed.cells:
        if cell.cell_type == "code":
            assert not [o for o in cell.outputs if o.output_type == "error"]


def test_notebook_plans_are_valid(executed):
    checks = _cells(executed, "check")
    assert len(checks) == 2  # the peg-in-hole plan and the stack's
    for cell in checks:
        assert _stdout(cell).startswith("plan check: VALID"), _stdout(cell)


def test_notebook_shows_pictures_viewer_and_table(executed):
    (render,) = _cells(executed, "render")
    assert len(_mime(render, "image/png")) == 3  # the peg's sheet, the stack's disassembly and assembly
    (viewer,) = _cells(executed, "viewer")
    assert any("<iframe" in h for h in _mime(viewer, "text/html"))  # trimesh's three.js viewer
    (table,) = _cells(executed, "table")
    (html,) = _mime(table, "text/html")
    assert html.count("<tr>") == 1 + 6  # header, 3 removals and 3 assembly steps
