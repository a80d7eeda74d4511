"""The command line's persistent compilation cache: where it lives, how to move or
turn it off, and setting it up before anything is compiled.

Every ``jaxplace`` command keeps the programs it compiles in JAX's persistent
compilation cache, so that a second run of the same command on the same machine
loads them instead of compiling them again. The cache changes how long a run takes,
never what it computes. The library itself (``import jaxplace``) leaves JAX's
configuration alone: only ``cli.main`` calls ``configure``.

Where, in order (the first that applies wins):

1. ``--no-cache``: no cache for this command (not even one configured for JAX);
   ``--cache-dir DIR``: the cache root is ``DIR``. The two flags exclude each other.
2. A cache configured for JAX itself (``JAX_COMPILATION_CACHE_DIR``, or
   ``jax.config.update("jax_compilation_cache_dir", ...)`` before ``cli.main`` runs
   in a Python process): used exactly as configured, JAX's thresholds included.
3. ``JAXPLACE_NO_CACHE`` set to anything but empty or ``0``: no cache;
   ``JAXPLACE_CACHE_DIR=DIR``: the cache root is ``DIR``. An empty value counts as
   unset (as in the XDG convention).
4. The root ``$XDG_CACHE_HOME/jaxplace`` (an absolute ``XDG_CACHE_HOME``), else
   ``~/.cache/jaxplace``.

The entries go into a subfolder of the root per jaxplace, jax and jaxlib version
(``version_folder``). JAX's own key (a hash of the program, the jaxlib version, the
backend, the compile options and the XLA flags) already keeps an entry from being
loaded for a program it was not compiled from, and a change in jaxplace's code changes
the programs it traces; the subfolder keeps each version's entries apart, so that the
folder of a version no longer installed can be deleted whole (deleting any of it at
any time is safe: the next run compiles again) and a new version starts with an empty
folder instead of one grown by old ones. The folder is named by its absolute path:
the compile options JAX hashes hold a path inside it, so a folder copied or moved
elsewhere starts over.

Every program is cached, however quickly it compiles (``MIN_COMPILE_TIME_S``; JAX's
default, 1 s, would leave out most of the many small programs of a CPU run), unless
``JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS`` is set. Entries of any size are kept
(JAX's default).

A root that cannot be used (it cannot be created, it is a file, it is not writable)
turns the cache off for the command, with one warning line on stderr; the command
runs as without the cache.

Runs that share a cache folder (two commands at once, the processes of one
multi-process run: only process 0 writes) are safe. JAX writes an entry under a name
of its own (the program's key) and never rewrites one it finds; two runs compiling
the same program at once may both write it, and the one that writes last leaves a
complete entry. Every entry read is checked (its compressed stream must be
complete): one read while another run is still writing it, or cut short by a run
killed while writing it, is not used: JAX warns and compiles the program. Results
never depend on the cache.
"""

from __future__ import annotations

import os
import sys
import tempfile
from collections.abc import Mapping
from pathlib import Path

#: Moves the cache root (``--cache-dir``).
ENV_DIR = "JAXPLACE_CACHE_DIR"
#: Turns the cache off (``--no-cache``).
ENV_OFF = "JAXPLACE_NO_CACHE"
#: JAX's own setting of a cache folder; when set it is used as is.
JAX_ENV_DIR = "JAX_COMPILATION_CACHE_DIR"
#: JAX's compile-time threshold; when set the CLI leaves it to JAX.
JAX_ENV_MIN_TIME = "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"
#: The shortest compilation whose program is kept: every one (BENCHMARKS.md,
#: "Compilation cache: first and second run").
MIN_COMPILE_TIME_S = 0.0


class CacheError(Exception):
    """A wrong use of the cache flags (both given, an empty path): a usage error."""


def version_folder() -> str:
    """The subfolder of the root for this jaxplace, jax and jaxlib version."""
    import jax
    import jaxlib

    import jaxplace

    return f"jaxplace-{jaxplace.__version__}_jax-{jax.__version__}_jaxlib-{jaxlib.__version__}"


def default_root(environ: Mapping[str, str]) -> Path:
    """``$XDG_CACHE_HOME/jaxplace`` for an absolute ``XDG_CACHE_HOME``, else ``~/.cache/jaxplace``."""
    xdg = environ.get("XDG_CACHE_HOME", "")
    if xdg and os.path.isabs(xdg):
        return Path(xdg) / "jaxplace"
    return Path(os.path.expanduser("~")) / ".cache" / "jaxplace"


def _on(value: str | None) -> bool:
    return value is not None and value.strip() not in ("", "0")


def choose(no_cache: bool, cache_dir: str | None, environ: Mapping[str, str], jax_dir: str | None):
    """What the command does, by the rules of this module's docstring: ``"off"``,
    ``"jax"`` (a cache configured for JAX, ``jax_dir`` or ``JAX_COMPILATION_CACHE_DIR``,
    used as is) or the root folder (a ``Path``) whose version subfolder holds the
    entries."""
    if no_cache and cache_dir is not None:
        raise CacheError("--no-cache and --cache-dir exclude each other")
    if no_cache:
        return "off"
    if cache_dir is not None:
        if not cache_dir.strip():
            raise CacheError("--cache-dir: an empty path")
        return Path(os.path.expanduser(cache_dir))
    if jax_dir or environ.get(JAX_ENV_DIR):
        return "jax"
    if _on(environ.get(ENV_OFF)):
        return "off"
    if environ.get(ENV_DIR):
        return Path(os.path.expanduser(environ[ENV_DIR]))
    return default_root(environ)


def usable(folder: Path) -> str | None:
    """Why ``folder`` cannot hold the cache (None: it can): it is created if missing
    and a file is written into it and removed."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as e:
        return e.strerror or type(e).__name__
    return None


def configure(
    no_cache: bool = False,
    cache_dir: str | None = None,
    environ: Mapping[str, str] | None = None,
    *,
    prog: str = "jaxplace",
) -> str | None:
    """Set JAX's persistent compilation cache up for this process (before anything is
    compiled); returns the folder the entries go to, or None for no cache. A folder
    that cannot be used is one line ``{prog}: warning: ...`` on stderr."""
    import jax

    environ = os.environ if environ is None else environ
    choice = choose(no_cache, cache_dir, environ, jax.config.jax_compilation_cache_dir)
    if choice == "off":
        if jax.config.jax_compilation_cache_dir is not None:
            jax.config.update("jax_enable_compilation_cache", False)
        return None
    if choice == "jax":
        return jax.config.jax_compilation_cache_dir if jax.config.jax_enable_compilation_cache else None
    folder = (choice / version_folder()).absolute()  # one folder, one name (JAX's key holds it)
    reason = usable(folder)
    if reason is not None:
        print(f"{prog}: warning: compiling without the cache: cannot write to {folder} ({reason})", file=sys.stderr)
        return None
    jax.config.update("jax_compilation_cache_dir", str(folder))
    if JAX_ENV_MIN_TIME not in environ:
        jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_TIME_S)
    return str(folder)


__all__ = [
    "ENV_DIR",
    "ENV_OFF",
    "JAX_ENV_DIR",
    "JAX_ENV_MIN_TIME",
    "MIN_COMPILE_TIME_S",
    "CacheError",
    "choose",
    "configure",
    "default_root",
    "usable",
    "version_folder",
]
