"""The notebooks are saved without outputs and run top to bottom without an error.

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

from tests.fixtures import ROOT

QUICKSTART = ROOT / "notebooks" / "01_quickstart.ipynb"
REPRODUCE = ROOT / "notebooks" / "02_reproduce_paper.ipynb"
TUNING = ROOT / "notebooks" / "03_tuning.ipynb"
SWEEPS = ROOT / "notebooks" / "04_sweeps.ipynb"
NEXT_OBJECT = ROOT / "notebooks" / "05_next_object.ipynb"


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


def _execute(path: Path, tmp_path: Path, monkeypatch, timeout: int = 600) -> list:
    """Run the notebook in ``tmp_path`` (its working folder); the outputs of its code
    cells, none of them an error (``execute`` raises on the first failing cell)."""
    name, jupyter_path = _kernel_spec(tmp_path)
    monkeypatch.setenv("JUPYTER_PATH", str(jupyter_path))
    nb = nbformat.read(path, as_version=4)
    client = NotebookClient(
        nb, kernel_name=name, timeout=timeout, allow_errors=False, resources={"metadata": {"path": str(tmp_path)}}
    )
    client.execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    return outputs


def _text(outputs) -> str:
    return "".join(o.get("text", "") for o in outputs if o.output_type == "stream")


def _markdown(outputs) -> str:
    return "".join(o.get("data", {}).get("text/markdown", "") for o in outputs if o.output_type == "display_data")


def _images(outputs, kinds=("image/png",)) -> list:
    return [o for o in outputs if o.output_type == "display_data" and any(k in o.get("data", {}) for k in kinds)]


@pytest.mark.parametrize(
    "path",
    [QUICKSTART, REPRODUCE, TUNING, SWEEPS, NEXT_OBJECT],
    ids=["quickstart", "reproduce", "tuning", "sweeps", "next_object"],
)
def test_notebook_is_saved_without_outputs(path):
    nb = nbformat.read(path, as_version=4)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code, "the notebook has no code cells"
    assert all(not c.outputs and c.execution_count is None for c in code)


def test_quickstart_notebook_executes(tmp_path, monkeypatch):
    outputs = _execute(QUICKSTART, tmp_path, monkeypatch, timeout=240)
    text = _text(outputs)
    assert "apartment" in text and "observations in one call" in text
    assert len(_images(outputs)) >= 2, "expected the environment and the plan figures"


def test_reproduce_notebook_executes(tmp_path, monkeypatch):
    """The small evaluation runs end to end: Table I beside the paper's, Fig. 2, Fig. 4."""
    outputs = _execute(REPRODUCE, tmp_path, monkeypatch)
    markdown = _markdown(outputs)
    assert "Paired t-tests" in markdown and "paper" in markdown.lower()
    assert len(_images(outputs, ("image/png", "image/gif"))) >= 2, "expected Fig. 2 and Fig. 4"
    assert (tmp_path / "fig2_belief_std.png").stat().st_size > 1000


def test_sweeps_notebook_executes(tmp_path, monkeypatch):
    """A small sweep runs, resumes with nothing left to do, and plots every metric;
    the kinematic-against-MJX cell runs or says why not."""
    from jaxplace.sim.dynamics import BACKENDS
    from jaxplace.sim.metrics import METRICS

    outputs = _execute(SWEEPS, tmp_path, monkeypatch)
    text = _text(outputs)
    assert "simulated 6 combination(s), 0 already done" in text
    assert "simulated 0 combination(s), 6 already done" in text
    images = _images(outputs)
    if "mjx" in BACKENDS:
        assert "MJX robots: simulated 6" in text and len(images) == 2 * len(METRICS)
    else:
        assert "skipped: no 'mjx' dynamics backend" in text and len(images) == len(METRICS)
    assert len((tmp_path / "sweep_kinematic" / "results.csv").read_text().splitlines()) == 1 + 6 * 3


def test_tuning_notebook_executes(tmp_path, monkeypatch):
    """A tiny tuning run end to end: loss curves, the tuned parameters, the exact Table I."""
    outputs = _execute(TUNING, tmp_path, monkeypatch)
    markdown = _markdown(outputs)
    assert "Paired t-tests" in markdown and "tuned" in markdown and "`sig_k`" in markdown
    assert _images(outputs), "expected the loss curves"
    text = _text(outputs)
    assert "surrogate" in text and "exact" in text and '"eps_d"' in text


def test_next_object_notebook_executes(tmp_path, monkeypatch):
    """The example flat's log: the counted and prediction-fitted models scored on the
    held-out day, a short decision fit, the transitions figure, the exact closed loop."""
    outputs = _execute(NEXT_OBJECT, tmp_path, monkeypatch, timeout=300)
    markdown = _markdown(outputs)
    assert "log-likelihood per transition" in markdown and "prediction-fitted" in markdown
    assert "time until assistance" in markdown and "decision-fitted, its parameters" in markdown
    assert _images(outputs), "expected the transitions figure"
    text = _text(outputs)
    assert "prediction fit: best step" in text and "decision fit: best step" in text
