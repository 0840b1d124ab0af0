"""Execute every committed notebook so they cannot rot: a failing cell fails the suite."""

from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

NOTEBOOKS = sorted((Path(__file__).parent.parent / "notebooks").glob("*.ipynb"))


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_executes(path, tmp_path):
    nb = nbformat.read(path, as_version=4)
    # a notebook names the optional extras it needs (metadata shelljax.requires), so the
    # suite passes on the README install and runs it where the extra is installed
    for module in nb.metadata.get("shelljax", {}).get("requires", []):
        pytest.importorskip(module)
    client = nbclient.NotebookClient(
        nb, timeout=240, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    )
    client.execute()  # raises CellExecutionError on the first failing cell
    errors = [
        o
        for c in nb.cells
        if c.cell_type == "code"
        for o in c.get("outputs", [])
        if o.get("output_type") == "error"
    ]
    assert not errors


def test_there_are_notebooks():
    assert len(NOTEBOOKS) >= 1


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebooks_name_the_extras_they_import(path):
    # an optional package a notebook needs must be declared, or the README-only install
    # fails on it (the widget notebook catches anywidget's ImportError itself)
    optional = {"svgelements": "read_svg", "dask": "executor='dask'"}
    nb = nbformat.read(path, as_version=4)
    code = "\n".join(c.source for c in nb.cells if c.cell_type == "code")
    declared = set(nb.metadata.get("shelljax", {}).get("requires", []))
    for module, marker in optional.items():
        if f"import {module}" in code or marker in code:
            assert module in declared, f"{path.name} uses {module}: declare it"
