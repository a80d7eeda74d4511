"""The quickstart notebook runs top to bottom without an error.

The kernel is this test's own interpreter (``sys.executable``, through a kernel spec
written to a temporary Jupyter path), with the repository on its ``PYTHONPATH``, so
the notebook sees the same jaxplace whether it is installed or not.
"""

import json
import os
import sys
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOK = ROOT / "notebooks" / "01_quickstart.ipynb"


def _kernel_spec(tmp_path: Path) -> tuple[str, Path]:
    name = "jaxplace-test"
    spec_dir = tmp_path / "jupyter" / "kernels" / name
    spec_dir.mkdir(parents=True)
    env = {
        "PYTHONPATH": os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p),
        "JAX_PLATFORMS": "cpu",
    }
    spec = {
        "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        "display_name": "jaxplace test kernel",
        "language": "python",
        "env": env,
    }
    (spec_dir / "kernel.json").write_text(json.dumps(spec))
    return name, tmp_path / "jupyter"


def test_notebook_is_saved_without_outputs():
    nb = nbformat.read(NOTEBOOK, as_version=4)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code, "the notebook has no code cells"
    assert all(not c.outputs and c.execution_count is None for c in code)


def test_quickstart_notebook_executes(tmp_path, monkeypatch):
    name, jupyter_path = _kernel_spec(tmp_path)
    monkeypatch.setenv("JUPYTER_PATH", str(jupyter_path))
    nb = nbformat.read(NOTEBOOK, as_version=4)
    client = NotebookClient(
        nb,
        kernel_name=name,
        timeout=240,
        allow_errors=False,
        resources={"metadata": {"path": str(tmp_path)}},
    )
    client.execute()  # raises CellExecutionError on the first failing cell
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"]
    assert not errors
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    images = [o for o in outputs if o.output_type == "display_data" and "image/png" in o.get("data", {})]
    text = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
    assert "apartment" in text and "observations in one call" in text
    assert len(images) >= 2, "expected the environment and the plan figures"


REPRODUCE = ROOT / "notebooks" / "02_reproduce_paper.ipynb"


def test_reproduce_notebook_is_saved_without_outputs():
    nb = nbformat.read(REPRODUCE, as_version=4)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code and all(not c.outputs and c.execution_count is None for c in code)


def test_reproduce_notebook_executes(tmp_path, monkeypatch):
    """The small evaluation runs end to end: Table I beside the paper's, Fig. 2, Fig. 4."""
    name, jupyter_path = _kernel_spec(tmp_path)
    monkeypatch.setenv("JUPYTER_PATH", str(jupyter_path))
    nb = nbformat.read(REPRODUCE, as_version=4)
    client = NotebookClient(
        nb, kernel_name=name, timeout=600, allow_errors=False, resources={"metadata": {"path": str(tmp_path)}}
    )
    client.execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    markdown = "".join(o.get("data", {}).get("text/markdown", "") for o in outputs if o.output_type == "display_data")
    assert "Paired t-tests" in markdown and "paper" in markdown.lower()
    images = [
        o
        for o in outputs
        if o.output_type == "display_data" and ("image/png" in o.get("data", {}) or "image/gif" in o.get("data", {}))
    ]
    assert len(images) >= 2, "expected Fig. 2 and Fig. 4"
    assert (tmp_path / "fig2_belief_std.png").stat().st_size > 1000


SWEEPS = ROOT / "notebooks" / "04_sweeps.ipynb"
TUNING = ROOT / "notebooks" / "03_tuning.ipynb"


@pytest.mark.parametrize("path", [SWEEPS, TUNING], ids=["sweeps", "tuning"])
def test_later_notebooks_are_saved_without_outputs(path):
    nb = nbformat.read(path, as_version=4)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code and all(not c.outputs and c.execution_count is None for c in code)


def test_sweeps_notebook_executes(tmp_path, monkeypatch):
    """A small sweep runs, resumes with nothing left to do, and plots every metric;
    the kinematic-against-MJX cell runs or says why not."""
    from jaxplace.sim.dynamics import BACKENDS
    from jaxplace.sim.metrics import METRICS

    name, jupyter_path = _kernel_spec(tmp_path)
    monkeypatch.setenv("JUPYTER_PATH", str(jupyter_path))
    nb = nbformat.read(SWEEPS, as_version=4)
    client = NotebookClient(
        nb, kernel_name=name, timeout=600, allow_errors=False, resources={"metadata": {"path": str(tmp_path)}}
    )
    client.execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    text = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
    assert "simulated 6 combination(s), 0 already done" in text
    assert "simulated 0 combination(s), 6 already done" in text
    images = [o for o in outputs if o.output_type == "display_data" and "image/png" in o.get("data", {})]
    if "mjx" in BACKENDS:
        assert "MJX robots: simulated 6" in text and len(images) == 2 * len(METRICS)
    else:
        assert "skipped: no 'mjx' dynamics backend" in text and len(images) == len(METRICS)
    assert len((tmp_path / "sweep_kinematic" / "results.csv").read_text().splitlines()) == 1 + 6 * 3


def test_tuning_notebook_executes(tmp_path, monkeypatch):
    """A tiny tuning run end to end: loss curves, the tuned parameters, the exact Table I."""
    name, jupyter_path = _kernel_spec(tmp_path)
    monkeypatch.setenv("JUPYTER_PATH", str(jupyter_path))
    nb = nbformat.read(TUNING, as_version=4)
    client = NotebookClient(
        nb, kernel_name=name, timeout=600, allow_errors=False, resources={"metadata": {"path": str(tmp_path)}}
    )
    client.execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    markdown = "".join(o.get("data", {}).get("text/markdown", "") for o in outputs if o.output_type == "display_data")
    assert "Paired t-tests" in markdown and "tuned" in markdown and "`sig_k`" in markdown
    images = [o for o in outputs if o.output_type == "display_data" and "image/png" in o.get("data", {})]
    assert images, "expected the loss curves"
    text = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
    assert "surrogate" in text and "exact" in text and '"eps_d"' in text
