"""notebooks/design.ipynb runs end to end at its quick size (N = 10 poses, 30 steps, 3 starts,
T = 4 machines, a 3 x 3 design map)."""

import os

import nbformat
from conftest import executed_notebook_outputs

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_design_notebook_runs(tmp_path, monkeypatch):
    notebook = nbformat.read(os.path.join(ROOT, "notebooks", "design.ipynb"), as_version=4)
    monkeypatch.setenv("JAXCAL_NOTEBOOK_QUICK", "1")
    # The kernel's time is XLA's compilation of a dozen programs (second derivatives through the
    # implicit kinematics); without LLVM's optimisation passes it takes a third less, and the
    # numbers the notebook prints are the same.
    monkeypatch.setenv("XLA_FLAGS", (os.environ.get("XLA_FLAGS", "") + " --xla_backend_optimization_level=0").strip())
    outputs = executed_notebook_outputs(notebook, tmp_path)
    text = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
    assert "optimised" in text and "max position error median" in text and "best on the map" in text
    # The criterion over the optimisation, the poses, the Monte Carlo distributions, the map.
    images = [o for o in outputs if o.output_type == "display_data" and "image/png" in o.get("data", {})]
    assert len(images) == 4
