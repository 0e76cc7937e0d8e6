"""notebooks/design.ipynb runs end to end at its quick size (N = 10 poses, 30 steps, 3 starts,
T = 4 machines, a 3 x 3 design map)."""

import os

import nbformat
from nbclient import NotebookClient

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_design_notebook_runs(tmp_path, monkeypatch):
    notebook = nbformat.read(os.path.join(ROOT, "notebooks", "design.ipynb"), as_version=4)
    monkeypatch.setenv("JAXCAL_NOTEBOOK_QUICK", "1")
    # The kernel's time is XLA's compilation of a dozen programs (second derivatives through the
    # implicit kinematics); without LLVM's optimisation passes it takes a third less, and the
    # numbers the notebook prints are the same.
    monkeypatch.setenv("XLA_FLAGS", (os.environ.get("XLA_FLAGS", "") + " --xla_backend_optimization_level=0").strip())
    NotebookClient(notebook, timeout=600, kernel_name="python3",
                   resources={"metadata": {"path": str(tmp_path)}}).execute()
    code = [cell for cell in notebook.cells if cell.cell_type == "code"]
    assert all(cell.get("execution_count") for cell in code)  # every cell ran
    outputs = [o for cell in code for o in cell.get("outputs", [])]
    assert not [o for o in outputs if o.output_type == "error"]
    text = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
    assert "optimised" in text and "max position error median" in text and "best on the map" in text
    # The criterion over the optimisation, the poses, the Monte Carlo distributions, the map.
    images = [o for o in outputs if o.output_type == "display_data" and "image/png" in o.get("data", {})]
    assert len(images) == 4
