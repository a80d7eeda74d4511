"""Test configuration: strict dtype promotion, runtime shape checks, one compilation
cache, XLA's quick compile level, the order of the files, and the shared fixtures of
``tests/fixtures.py``.

The tests are laid out like the package (``tests/core`` for ``jaxplace/core``, ...;
the whole repository's checks, its pages, notebooks and layers, at the top) and run
in parallel (``pytest-xdist``, ``addopts`` in ``pyproject.toml``: one worker per
core, at most 4, each file whole on one worker); ``-n 0`` runs them in one process.

jaxtyping annotations in the package are checked with beartype on every call made
by the tests (the import hook must be installed before jaxplace is imported).

Every program compiled during one run goes into JAX's persistent compilation cache in
a folder made for this run (and removed at its end): the test process, the
``pytest-xdist`` workers and every interpreter the tests start (command lines,
notebook kernels: they inherit the environment) compile a program once between them.
The folder is new for each run, so no run starts with compilations of another.
"""

import os
import shutil
import tempfile

#: The run's cache folder; set by the process that starts the run (the xdist
#: controller, or the only process) and inherited by the workers and subprocesses.
CACHE_ENV = "JAXPLACE_TEST_COMPILATION_CACHE"
_OWN_CACHE = CACHE_ENV not in os.environ
if _OWN_CACHE:
    os.environ[CACHE_ENV] = tempfile.mkdtemp(prefix="jaxplace-tests-jax-cache-")
os.environ["JAX_COMPILATION_CACHE_DIR"] = os.environ[CACHE_ENV]
os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0"  # every program, however quick to compile
os.environ["JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES"] = "-1"  # however small

#: XLA's backend optimisations off (level 0) for every program of the run: most of the
#: tests' time is compiling small programs that then run once or twice, and the
#: optimising backend is most of a compilation on the CPU. What the tests check (values
#: within their tolerances, batched equal to one by one, gradients equal to finite
#: differences) holds at any level. Subprocesses and notebook kernels inherit it.
OPT_LEVEL = "--xla_backend_optimization_level=0"
if OPT_LEVEL not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {OPT_LEVEL}".strip()
os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("MPLBACKEND", "Agg")

import jax  # noqa: E402
from jaxtyping import install_import_hook  # noqa: E402

jax.config.update("jax_numpy_dtype_promotion", "strict")
jax.config.update("jax_numpy_rank_promotion", "raise")

with install_import_hook("jaxplace", "beartype.beartype"):
    import jaxplace  # noqa: F401,E402

#: The shared helpers and fixtures (imported after the hook above, as jaxplace must be).
pytest_plugins = ("tests.fixtures",)


#: The files that take longest (the notebooks' kernels, the sharded runs' subprocesses,
#: the tuning runs), started first, so that the workers of a parallel run
#: (pytest-xdist, one file per worker at a time, in this order) end at about the same
#: time; the others follow in their usual order.
LONGEST_FIRST = (
    "test_docs.py",
    "test_notebook.py",
    "test_sharding.py",
    "test_tune.py",
    "test_mjx.py",
    "test_sweep.py",
    "test_sim_gradients.py",
    "test_planner.py",
    "test_geodesic.py",
    "test_scenario.py",
)


def pytest_collection_modifyitems(config, items):
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: file order kept within


def pytest_unconfigure(config):
    if _OWN_CACHE:
        shutil.rmtree(os.environ[CACHE_ENV], ignore_errors=True)
