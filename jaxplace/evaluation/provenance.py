"""The provenance record of a run: what every JSON output of a command starts with
(the command, the versions, the devices, the compilation cache) and how it names its
seeds and environments.

``evaluate`` (``pipeline.evaluation``), ``sweep`` (``sweep.report.record``) and
``tune`` (``tune.report.record``) build their records from these, so a field means
the same in every output.
"""

from __future__ import annotations

import jax

#: How the heading noise of trajectory ``i`` is drawn (the same in every command).
HEADING_NOISE = "jax.random.fold_in(PRNGKey({seed}), trajectory index{within})"
#: How the Q-learning baseline's training paths are drawn.
QLEARNING_PATHS = "sampling.training_paths(seed={seed}) (stream 'qlearning')"


def header(command: str, devices: list[str] | None = None) -> dict:
    """``command``, the jaxplace and jax versions, the first device, the devices the
    run was sharded over (default: the first device) and the compilation cache's
    folder (``compilation_cache``). Like the devices, the cache can change how long
    the run took, never its results."""
    import jaxplace

    first = str(jax.devices()[0])
    return {
        "command": command,
        "jaxplace_version": jaxplace.__version__,
        "jax_version": jax.__version__,
        "device": first,
        "devices": list(devices) if devices else [first],
        "compilation_cache": compilation_cache(),
    }


def compilation_cache() -> str | None:
    """The folder of JAX's persistent compilation cache in this process (None: none)."""
    return jax.config.jax_compilation_cache_dir if jax.config.jax_enable_compilation_cache else None


def seeds(seed: int, training: str, trajectories, *, within: str = "") -> dict:
    """The streams drawn from ``seed``: training sequences, trajectories, the
    Q-learning baseline's paths and the heading noise (``within``: of which set the
    trajectory index counts, e.g. " within each split")."""
    return {
        "training_sequences": training,
        "trajectories": trajectories,
        "qlearning_paths": QLEARNING_PATHS.format(seed=seed),
        "heading_noise": HEADING_NOISE.format(seed=seed, within=within),
    }


def environment(env, source: str, **extra) -> dict:
    """An environment as recorded: name, where it came from, shape, resolution,
    objects (and ``extra`` fields)."""
    return {
        "name": env.name,
        "source": source,
        "shape": list(env.shape),
        "resolution": env.resolution,
        **extra,
        "objects": env.num_objects,
    }


__all__ = ["HEADING_NOISE", "QLEARNING_PATHS", "compilation_cache", "environment", "header", "seeds"]
