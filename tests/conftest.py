"""Test configuration: strict dtype promotion and runtime shape checks.

jaxtyping annotations in the package are checked with beartype on every call made
by the tests (the import hook must be installed before jaxplace is imported).
"""

import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("MPLBACKEND", "Agg")

import jax  # noqa: E402
from jaxtyping import install_import_hook  # noqa: E402

jax.config.update("jax_numpy_dtype_promotion", "strict")
jax.config.update("jax_numpy_rank_promotion", "raise")

with install_import_hook("jaxplace", "beartype.beartype"):
    import jaxplace  # noqa: F401,E402
