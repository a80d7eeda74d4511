"""The command line's compilation cache (``jaxplace.cli.cache``): two ``plan`` runs
at once on one empty folder both succeed alike and fill the version's folder, a later
identical run compiles nothing, ``--no-cache`` writes nothing, a cache configured for
JAX wins, an unusable folder costs one warning line, and importing jaxplace changes
no JAX setting.

The commands run as subprocesses with the test run's own JAX cache settings removed
from their environment (``tests/conftest.py`` sets them for everything else), so that
the command line's own defaults are what is tested. JAX reports every compilation
request and every cache hit through ``jax.monitoring``; a run "compiles nothing" when
every request was a hit.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import jax
import pytest

from jaxplace.cli import build_parser
from jaxplace.cli import cache as cli_cache
from jaxplace.evaluation import provenance
from tests.fixtures import ROOT

#: One scenario on a small map: two programs to compile (fields, plan), quickly.
SCENARIO = {
    "resolution": 0.25,
    "map": ["######", "#....#", "#....#", "######"],
    "objects": [{"class": "bed", "cell": [1, 1]}, {"class": "cup", "cell": [2, 4]}],
    "human": {"cell": [2, 2], "theta": 0.0, "speed": 0.5},
    "params": {"n_max": 2},
}
#: Runs ``jaxplace.cli.main(argv)`` (``argv`` after the counts file) and writes how
#: many compilations JAX was asked for and how many the persistent cache served.
COUNTING = """
import json, sys
from jax import monitoring
counts = {"compiles": 0, "hits": 0}
def on_duration(event, duration, **kw):
    if event == "/jax/core/compile/backend_compile_duration":
        counts["compiles"] += 1
def on_event(event, **kw):
    if event == "/jax/compilation_cache/cache_hits":
        counts["hits"] += 1
monitoring.register_event_duration_secs_listener(on_duration)
monitoring.register_event_listener(on_event)
from jaxplace.cli import main
rc = main(sys.argv[2:])
open(sys.argv[1], "w").write(json.dumps(counts))
sys.exit(rc)
"""
#: The test run's and the user's cache settings, none of which a subprocess here inherits.
CLEARED = (
    "JAX_COMPILATION_CACHE_DIR",
    "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS",
    "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES",
    "JAX_ENABLE_COMPILATION_CACHE",
    cli_cache.ENV_DIR,
    cli_cache.ENV_OFF,
    "XDG_CACHE_HOME",
)


def _env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in CLEARED}
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    env.update(extra)
    return env


def _start(tmp_path: Path, name: str, *argv: str, **env: str) -> tuple[subprocess.Popen, Path]:
    counts, scenario = tmp_path / f"{name}.counts.json", tmp_path / "scenario.json"
    scenario.write_text(json.dumps(SCENARIO))
    cmd = [sys.executable, "-c", COUNTING, str(counts), *argv, "plan", str(scenario)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env(**env), cwd=tmp_path)
    return proc, counts


def _finish(started) -> tuple[subprocess.CompletedProcess, dict]:
    proc, counts = started
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err), json.loads(counts.read_text())


def _plan(tmp_path: Path, name: str, *argv: str, **env: str):
    return _finish(_start(tmp_path, name, *argv, **env))


def _entries(folder: Path) -> set[str]:
    return {p.name for p in folder.glob("*-cache")} if folder.is_dir() else set()


def _files(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob("*") if p.is_file()) if folder.exists() else []


def test_runs_at_once_fill_the_version_folder_and_a_later_run_compiles_nothing(tmp_path):
    """Two runs started together on one empty cache folder both succeed with the same
    output and leave one entry per program in the version's folder (the default
    root under ``XDG_CACHE_HOME``); a third identical run loads every program."""
    xdg = tmp_path / "xdg"
    folder = xdg / "jaxplace" / cli_cache.version_folder()
    a, b = _start(tmp_path, "a", XDG_CACHE_HOME=str(xdg)), _start(tmp_path, "b", XDG_CACHE_HOME=str(xdg))
    (ra, ca), (rb, cb) = _finish(a), _finish(b)
    assert ra.stdout == rb.stdout and json.loads(ra.stdout)["results"][0]["valid"]
    assert ca["compiles"] == cb["compiles"] > 0
    entries = _entries(folder)
    assert len(entries) == ca["compiles"]  # every program, however quickly it compiled
    assert [p.parent for p in _files(xdg)] == [folder] * len(entries)  # nothing else, nowhere else

    rc, cc = _plan(tmp_path, "c", XDG_CACHE_HOME=str(xdg))
    assert cc == {"compiles": ca["compiles"], "hits": ca["compiles"]}  # every program loaded, none compiled
    assert _entries(folder) == entries
    assert rc.stdout == ra.stdout
    assert "Traceback" not in ra.stderr + rb.stderr  # (a JAX warning on an entry read mid-write is allowed)
    assert rc.stderr == ""


def test_no_cache_writes_nothing(tmp_path):
    """``--no-cache`` turns off even a cache configured for JAX (``JAXPLACE_NO_CACHE``
    and the other rules: ``test_where_the_cache_goes``)."""
    ours, theirs = tmp_path / "ours", tmp_path / "jax"
    env = {cli_cache.ENV_DIR: str(ours), "JAX_COMPILATION_CACHE_DIR": str(theirs)}
    run, counts = _plan(tmp_path, "off", "--no-cache", **env)
    assert counts["compiles"] > 0 and counts["hits"] == 0
    assert not ours.exists() and not theirs.exists()
    assert run.stderr == ""


def test_a_cache_configured_for_jax_wins(tmp_path):
    ours, theirs = tmp_path / "ours", tmp_path / "jax"
    env = {cli_cache.ENV_DIR: str(ours), "JAX_COMPILATION_CACHE_DIR": str(theirs)}
    env["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0"  # the user's threshold, kept
    _, counts = _plan(tmp_path, "jax", **env)
    assert len(_entries(theirs)) == counts["compiles"] > 0  # JAX's folder as given, no version subfolder
    assert not ours.exists()


def test_an_unusable_folder_is_one_warning_line(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    run, counts = _plan(tmp_path, "blocked", "--cache-dir", str(blocker))
    assert counts["hits"] == 0
    lines = run.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("jaxplace: warning: compiling without the cache:"), run.stderr
    assert str(blocker) in lines[0]
    assert [r["valid"] for r in json.loads(run.stdout)["results"]] == [True]
    assert blocker.read_text() == "not a folder"


def test_importing_jaxplace_leaves_jax_config_alone(tmp_path):
    script = (
        "import jax, jaxplace, jaxplace.cli, jaxplace.cli.cache, jaxplace.evaluation\n"
        "print(jax.config.jax_compilation_cache_dir, jax.config.jax_persistent_cache_min_compile_time_secs)\n"
    )
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=_env(), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["None", "1.0"]


# --------------------------------------------------------------------------- in process


def test_where_the_cache_goes():
    home = os.path.expanduser("~")
    default = Path(home) / ".cache" / "jaxplace"
    cases = [
        # (no_cache, cache_dir, environment, JAX's own folder) -> choice
        ((False, None, {}, None), default),
        ((False, None, {"XDG_CACHE_HOME": "/x"}, None), Path("/x/jaxplace")),
        ((False, None, {"XDG_CACHE_HOME": "relative"}, None), default),  # XDG: a relative path is ignored
        ((False, None, {"XDG_CACHE_HOME": ""}, None), default),
        ((False, None, {cli_cache.ENV_DIR: "/c"}, None), Path("/c")),
        ((False, None, {cli_cache.ENV_DIR: ""}, None), default),  # empty: unset
        ((False, None, {cli_cache.ENV_OFF: "1", cli_cache.ENV_DIR: "/c"}, None), "off"),
        ((False, None, {cli_cache.ENV_OFF: "0"}, None), default),
        ((False, None, {cli_cache.ENV_OFF: ""}, None), default),
        ((False, None, {"JAX_COMPILATION_CACHE_DIR": "/j", cli_cache.ENV_DIR: "/c"}, None), "jax"),
        ((False, None, {cli_cache.ENV_OFF: "1"}, "/j"), "jax"),  # jax.config set by the user
        ((False, "/d", {"JAX_COMPILATION_CACHE_DIR": "/j", cli_cache.ENV_OFF: "1"}, "/j"), Path("/d")),  # a flag wins
        ((True, None, {"JAX_COMPILATION_CACHE_DIR": "/j"}, "/j"), "off"),
        ((False, "~/d", {}, None), Path(home) / "d"),
        ((False, None, {cli_cache.ENV_DIR: "~/e"}, None), Path(home) / "e"),
    ]
    for args, expected in cases:
        assert cli_cache.choose(*args) == expected, args
    for bad in [(True, "/d", {}, None), (False, " ", {}, None)]:
        with pytest.raises(cli_cache.CacheError):
            cli_cache.choose(*bad)


def test_the_flags_go_before_or_after_the_command():
    parse = build_parser().parse_args
    for argv in (["--no-cache", "plan", "f"], ["plan", "f", "--no-cache"]):
        a = parse(argv)
        assert (a.no_cache, a.cache_dir) == (True, None), argv
    for argv in (["--cache-dir", "d", "plan", "f"], ["plan", "f", "--cache-dir", "d"]):
        a = parse(argv)
        assert (a.no_cache, a.cache_dir) == (False, "d"), argv
    a = parse(["plan", "f"])
    assert (a.no_cache, a.cache_dir) == (False, None)


def test_the_version_folder_names_every_version():
    import jaxlib

    import jaxplace

    name = cli_cache.version_folder()
    assert name == f"jaxplace-{jaxplace.__version__}_jax-{jax.__version__}_jaxlib-{jaxlib.__version__}"


def test_the_record_names_the_cache():
    assert provenance.header("jaxplace evaluate")["compilation_cache"] == jax.config.jax_compilation_cache_dir
