"""Every notebook executes headless (nbclient) on the tiny debug configuration."""

import importlib.util
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

# figures each notebook must show: 01 frames, mesh and three run plots; 02 the grid-vs-net figure;
# 03 the comparison figure and both trajectories
MIN_FIGURES = {"01_quickstart": 5, "02_grid_vs_net": 1, "03_custom_ablation": 3}
NOTEBOOKS = sorted((Path(__file__).resolve().parent.parent / "notebooks").glob("*.ipynb"))


def test_the_three_notebooks_exist():
    assert [p.name for p in NOTEBOOKS] == ["01_quickstart.ipynb", "02_grid_vs_net.ipynb", "03_custom_ablation.ipynb"]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_the_committed_notebooks_open_with_their_plots(path):
    # make notebooks (notebooks/refresh.py) stores the outputs, so a code host shows the figures
    import base64

    nb = nbformat.read(path, as_version=4)
    images = [o["data"]["image/png"] for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []) if "image/png" in o.get("data", {})]
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []) if o.get("output_type") == "error"]
    assert len(images) >= MIN_FIGURES[path.stem] and not errors, f"{path.name}: run make notebooks"
    assert all(len(base64.b64decode(png)) < 250_000 for png in images)  # small PNGs


@pytest.mark.integration
@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_executes(path, tmp_path, monkeypatch):
    monkeypatch.setenv("NARUTOJAX_NOTEBOOK_SIZE", "debug")
    monkeypatch.setenv("NARUTOJAX_NOTEBOOK_STEPS", "10")
    monkeypatch.setenv("JAX_NUMPY_RANK_PROMOTION", "raise")
    nb = nbformat.read(path, as_version=4)
    client = NotebookClient(nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}})
    client.execute()
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []) if o.get("output_type") == "error"]
    assert not errors
    images = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []) if "image/png" in o.get("data", {})]
    assert len(images) >= MIN_FIGURES[path.stem]  # the figures were drawn
    if path.stem == "01_quickstart" and importlib.util.find_spec("viser") is not None:  # with the viewer extra: the inline 3D view
        html = [o["data"]["text/html"] for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []) if "text/html" in o.get("data", {})]
        assert any("<iframe" in h for h in html)
