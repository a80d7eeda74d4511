"""The commands the README and ``docs/*.md`` show run as written, at small sizes.

The conventions (``docs/README.md``): in a fenced code block tagged ``bash``, every
line (``\\``-continued lines joined, ``#`` comments dropped) that starts with
``jaxplace `` is a command, and so is every ``jaxplace ...`` after ``&&`` on such a
line. A block tagged ``text`` is a synopsis with placeholders and is not run; a
``bash`` block preceded by ``<!-- not run: REASON -->`` is not run either. Any other
``jaxplace`` command in a code block (``srun ... jaxplace evaluate``, a ``bash`` line
that does not start with it, a command in a ``json`` block) fails
``test_every_command_in_a_code_block_is_run_or_marked``. ``#`` comment lines right
after a command are its documented output and must appear in what it prints.

Each page's commands run in order (later ones read what earlier ones wrote), in
process (``jaxplace.cli.main``), in a temporary folder holding a copy of
``examples/``, as if typed at the repository's root. Each must exit with status 0 and
write what its page says (``outputs_missing``). The pages' own sizes take minutes
(540 trajectories, 100 optimiser steps), so ``small`` changes the sizes, never what a
command does, and says why for each change. A command that another page already
showed, on the same input files, runs once (``RAN``): the README's tour repeats the
guides. Other tests check the behaviour in depth; these check that the documented
commands work as written.
"""

from __future__ import annotations

import json
import re
import shlex
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
COMMANDS = ("plan", "demo", "evaluate", "sweep", "tune", "convert-log", "convert-plan", "convert-map", "replay")
#: A ``jaxplace`` command anywhere in a line (not ``import jaxplace``, ``jaxplace.sim``).
MENTION = re.compile(r"(?<![\w./-])jaxplace\s+(?:" + "|".join(map(re.escape, COMMANDS)) + r"|--version|--help)\b")
NOT_RUN = re.compile(r"^<!--\s*not run:\s*(\S.*?)\s*-->$")
FENCE = re.compile(r"^(`{3,}|~{3,})\s*([\w+-]*)")


@dataclass(frozen=True)
class Block:
    page: str
    line: int  # of the opening fence, 1-based
    lang: str
    lines: tuple[str, ...]
    not_run: str | None  # the marker's reason


@dataclass(frozen=True)
class Command:
    page: str
    line: int
    text: str  # as written, continuations joined
    argv: tuple[str, ...]  # after "jaxplace"
    output: str  # the documented output ("#" lines right after it), or ""


def blocks(text: str, page: str = "page.md") -> list[Block]:
    """The fenced code blocks of a markdown text, with the not-run marker above each."""
    out, lines, i = [], text.split("\n"), 0
    while i < len(lines):
        m = FENCE.match(lines[i].strip())
        if not m:
            i += 1
            continue
        fence, lang, start = m.group(1), m.group(2).lower(), i
        j = i + 1
        while j < len(lines) and not lines[j].strip().startswith(fence):
            j += 1
        above = next((lines[k].strip() for k in range(start - 1, -1, -1) if lines[k].strip()), "")
        marker = NOT_RUN.match(above)
        out.append(Block(page, start + 1, lang, tuple(lines[start + 1 : j]), marker.group(1) if marker else None))
        i = j + 1
    return out


def logical_lines(block: Block) -> list[tuple[int, str]]:
    """``(line number, text)`` with ``\\``-continued lines joined."""
    out, buf, first = [], "", None
    for k, raw in enumerate(block.lines):
        first = block.line + 1 + k if first is None else first
        if raw.rstrip().endswith("\\"):
            buf += raw.rstrip()[:-1] + " "
            continue
        out.append((first, buf + raw))
        buf, first = "", None
    if buf:
        out.append((first, buf))
    return out


def extract(block: Block) -> tuple[list[Command], list[str]]:
    """A block's commands to run, and the ``jaxplace`` commands in it the rules skip."""
    if block.lang == "text" or block.not_run is not None:
        return [], []
    found, skipped = [], []
    lines = logical_lines(block)
    for n, (lineno, line) in enumerate(lines):
        where = f"{block.page}:{lineno}"
        if block.lang not in ("bash", "sh", "shell"):
            skipped += [f"{where}: {line.strip()} (in a '{block.lang or 'untagged'}' block)"] if MENTION.search(line) else []
            continue
        try:
            tokens = shlex.split(line, comments=True)
        except ValueError as e:
            raise AssertionError(f"{where}: cannot split {line!r}: {e}") from e
        segments, seg = [], []
        for t in tokens:
            if t in ("&&", ";", "||"):
                segments.append(seg)
                seg = []
            else:
                seg.append(t)
        segments.append(seg)
        output = []
        for later in lines[n + 1 :]:
            if not later[1].lstrip().startswith("#"):
                break
            output.append(later[1].lstrip()[1:].strip())
        runnable = 0
        for seg in segments:
            if seg and seg[0] == "jaxplace":
                text = " ".join(seg)
                found.append(Command(block.page, lineno, text, tuple(seg[1:]), " ".join(output)))
                runnable += 1
        mentioned = len(MENTION.findall(" ".join(shlex.quote(t) for t in tokens)))
        if mentioned > runnable:
            skipped.append(f"{where}: {line.strip()}")
    return found, skipped


def page_commands(path: Path) -> tuple[list[Command], list[str]]:
    page = str(path.relative_to(ROOT))
    found, skipped = [], []
    for b in blocks(path.read_text(), page):
        f, s = extract(b)
        found += f
        skipped += s
    return found, skipped


# --------------------------------------------------------------------------- small sizes


def _flag(argv: list[str], name: str) -> str | None:
    return argv[argv.index(name) + 1] if name in argv else None


def _set(argv: list[str], name: str, value: str) -> None:
    if name in argv:
        argv[argv.index(name) + 1] = value
    else:
        argv += [name, value]


def small(argv: tuple[str, ...]) -> list[str]:
    """A command at the sizes of a test: the same command, on less data."""
    argv = list(argv)
    cmd = argv[0] if argv else ""
    if cmd == "evaluate":
        trajectories = _flag(argv, "--trajectories")
        if trajectories is None or trajectories.isdigit():
            # 540 sampled trajectories (the default; also 100000 and more on the pages)
            # take minutes: one per built-in home writes every file, and is the size of
            # the Table I of the small `tune` below, which then reuses the compiled loop
            # (the horizon stays the page's: tune has no --set max_time)
            _set(argv, "--trajectories", "8")
        if _flag(argv, "--dynamics") == "mjx":
            # 600 s of MJX bases are 24,000 physics steps per trajectory; 60 s show them
            argv += ["--set", "max_time=60"]
    elif cmd == "tune":
        # 100 optimiser steps (the default) or 150 take minutes: 2 show the whole path
        _set(argv, "--steps", "2")
        if _flag(argv, "--method") in ("random", "cmaes"):
            # a search of minutes: 2 candidates and one generation on the MIT home (its start
            # on the 33 validation trajectories, then 2 x 70 training and 33 validation)
            if "--budget-seconds" in argv:
                del argv[argv.index("--budget-seconds") : argv.index("--budget-seconds") + 2]
            _set(argv, "--population", "2")
            _set(argv, "--budget-evaluations", "206")
        if "--envs" not in argv and _flag(argv, "--trajectories") != "real":
            # 6 generated homes (96 trajectories) to tune on, Table I with 128: 3 homes
            # (the fewest that hold every class), 6 and 8 trajectories
            _set(argv, "--homes", "3")
            _set(argv, "--trajectories", "6")
            _set(argv, "--test-trajectories", "8")
    elif cmd == "replay" and "--no-animation" not in argv and "--max-frames" not in argv:
        # 300 frames of replay.gif take about 15 s on 2 cores: 30 draw the same animation
        argv += ["--max-frames", "30"]
    if cmd in ("evaluate", "tune", "sweep", "plan") and "--quiet" not in argv:
        argv.append("--quiet")  # no progress bars in the test's output
    return argv


#: Sweep configs as the test writes them: 128 trajectories per combination and a
#: second group of the static n_max (a second compilation) take minutes; 4 trajectories,
#: one group and a 60 s horizon run the same sweep over the dynamic grid. Each
#: replacement must apply, so that a changed config on the page is noticed here.
SMALL_CONFIG = {
    "examples/sweep.yaml": [
        ("trajectories: 128", "trajectories: 4"),
        ("n_max: [2, 4]", "n_max: [4]"),
        ("set: {max_time: 300}", "set: {max_time: 60}"),
    ],
}


def prepare_folder(tmp: Path) -> None:
    shutil.copytree(ROOT / "examples", tmp / "examples")
    for name, replacements in SMALL_CONFIG.items():
        path = tmp / name
        text = path.read_text()
        for old, new in replacements:
            assert old in text, f"{name} no longer holds {old!r}: update SMALL_CONFIG in tests/test_docs.py"
            text = text.replace(old, new)
        path.write_text(text)


# --------------------------------------------------------------------------- what each writes


def _files(folder: Path, names) -> list[str]:
    return [f"{folder / n}" for n in names if not (folder / n).is_file()]


def outputs_missing(argv: list[str], cwd: Path) -> list[str]:
    """What the command's page (and ``docs/cli.md``) says it writes, and is not there."""
    cmd = argv[0] if argv else ""
    out = _flag(argv, "--out")
    if cmd == "evaluate":
        return _files(cwd / (out or "results"), ["table1.md", "table1.csv", "table1.json", "per_trajectory.csv"])
    if cmd == "tune":
        model = [] if _flag(list(argv), "--next") in (None, "none") else ["next_model.json"]
        return _files(cwd / (out or "tuned"), ["params.json", "history.csv", "loss.png", "report.json", *model])
    if cmd == "sweep":
        folder = cwd / out
        missing = _files(folder, ["results.csv", "results.json", "sweep.json"])
        return missing + ([] if list(folder.glob("*.png")) else [f"{folder}/<metric>.png"])
    if cmd == "plan":
        path = cwd / out
        if not path.is_file():
            return [str(path)]
        scenarios = json.loads((cwd / argv[1]).read_text())
        results = json.loads(path.read_text())["results"]
        keys = {"valid", "belief", "w", "target", "utility_max"}
        n = len(scenarios.get("scenarios", [scenarios]))
        return [] if len(results) == n and all(keys <= set(r) for r in results) else [f"{path}: {n} results"]
    if cmd == "demo":
        return _files(cwd, [out or "jaxplace-demo.png"])
    if cmd == "convert-log":
        path = Path(out)
        split = _flag(argv, "--split-at") is not None
        names = [f"{path.stem}.train{path.suffix}", f"{path.stem}.test{path.suffix}"] if split else [path.name]
        return _files(cwd / path.parent, names)
    if cmd == "convert-plan":
        return _files(cwd, [out] + ([_flag(argv, "--overlay")] if "--overlay" in argv else []))
    if cmd == "convert-map":
        if argv[1].lower().endswith(".json"):  # an environment written as a Nav2 map folder
            return _files(cwd / out, ["map.yaml", "map.pgm", "objects.yaml"])
        return _files(cwd, [out])
    if cmd == "replay":
        folder = cwd / (out or "replay")
        names = ["metadata.yaml", "updates.csv", "report.json"] + ([] if "--no-animation" in argv else ["replay.gif"])
        goals = [] if list(folder.glob("goals.*")) else [f"{folder}/goals.db3|goals.mcap"]
        return _files(folder, names) + goals
    return []


# --------------------------------------------------------------------------- commands seen twice

#: ``run_key`` -> the folder the command ran in and where it is shown (this session).
RAN: dict[tuple, tuple[Path, str]] = {}


def run_key(argv: list[str], cwd: Path) -> tuple:
    """A command and the content of every file it names (what it reads)."""
    files = []
    for a in argv:
        path = cwd / a
        if path.is_file():
            files.append((a, path.read_bytes()))
        elif path.is_dir() and a != _flag(argv, "--out"):
            files += [(str(f), f.read_bytes()) for f in sorted(path.rglob("*")) if f.is_file()]
    return tuple(argv), tuple(files)


def output_paths(argv: list[str]) -> list[str]:
    cmd, out = argv[0], _flag(argv, "--out")
    if cmd == "convert-log" and _flag(argv, "--split-at") is not None:
        path = Path(out)
        return [str(path.with_name(f"{path.stem}.{part}{path.suffix}")) for part in ("train", "test")]
    default = {"evaluate": "results", "tune": "tuned", "demo": "jaxplace-demo.png", "replay": "replay"}.get(cmd)
    return [p for p in (out or default, _flag(argv, "--overlay")) if p]


def copy_outputs(argv: list[str], src: Path, dst: Path) -> None:
    for p in output_paths(argv):
        if (src / p).is_dir():
            shutil.copytree(src / p, dst / p, dirs_exist_ok=True)
        elif (src / p).is_file():
            (dst / p).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src / p, dst / p)


# --------------------------------------------------------------------------- the tests


def test_every_command_in_a_code_block_is_run_or_marked():
    """No page shows a ``jaxplace`` command that the extractor would skip unmarked."""
    skipped = [s for p in PAGES for s in page_commands(p)[1]]
    assert not skipped, "run these as written, or mark their block <!-- not run: REASON -->:\n" + "\n".join(skipped)
    for p in PAGES:
        for b in blocks(p.read_text(), p.name):
            if b.not_run is not None:
                assert b.lang in ("bash", "sh", "shell"), f"{p.name}:{b.line}: the marker is for bash blocks"


def test_the_extractor_finds_what_the_conventions_say():
    page = """
```bash
jaxplace evaluate --envs a.json \\
    --out r   # comment: jaxplace tune is not a command here
# wrote r
python -m venv .venv && jaxplace demo
```
```text
jaxplace plan FILE [--out OUT]
```
<!-- not run: needs a cluster -->
```bash
srun jaxplace evaluate
```
```python
import jaxplace
from jaxplace.cli import main
```
"""
    found, skipped = [], []
    for b in blocks(page):
        f, s = extract(b)
        found += f
        skipped += s
    assert [c.argv for c in found] == [("evaluate", "--envs", "a.json", "--out", "r"), ("demo",)]
    assert found[0].output == "wrote r" and found[0].line == 3 and found[1].output == ""
    assert skipped == []
    for bad in ("```bash\nsrun jaxplace evaluate --out r\n```", "```bash\n  cd x; sudo jaxplace tune\n```",
                '```json\n{"run": "jaxplace plan s.json"}\n```', "```\njaxplace demo\n```"):  # fmt: skip
        assert [s for b in blocks(bad) for s in extract(b)[1]], bad


def test_the_sweep_page_shows_the_example_config():
    """docs/sweeps.md's config block is ``examples/sweep.yaml``, which its command runs."""
    yaml = [b for b in blocks((ROOT / "docs" / "sweeps.md").read_text()) if b.lang == "yaml"]
    assert ["\n".join(b.lines) + "\n" for b in yaml] == [(ROOT / "examples" / "sweep.yaml").read_text()]


#: The pages that show commands (the others are checked by the guard test above only).
RUN_PAGES = [p for p in PAGES if page_commands(p)[0]]


def test_the_pages_that_show_commands_are_found():
    names = {str(p.relative_to(ROOT)) for p in RUN_PAGES}
    assert {"README.md", "docs/tuning.md", "docs/own-data.md", "docs/sweeps.md", "docs/table1.md"} <= names


@pytest.mark.parametrize("page", RUN_PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_the_commands_of_a_page_run_as_written(page, tmp_path, capsys, monkeypatch):
    from jaxplace.cli import main

    commands, _ = page_commands(page)
    prepare_folder(tmp_path)
    monkeypatch.chdir(tmp_path)
    timings = []
    for c in commands:
        argv = small(c.argv)
        key = run_key(argv, tmp_path)
        t0 = time.perf_counter()
        if key in RAN and c.output == "":
            # the same command on the same input files ran on an earlier page: its
            # outputs are copied, not computed again (README's tour repeats the guides)
            copy_outputs(argv, RAN[key][0], tmp_path)
            timings.append(f"   copied  {c.page}:{c.line}  jaxplace {shlex.join(argv)} (ran at {RAN[key][1]})")
        else:
            rc = main(argv)
            printed = capsys.readouterr()
            timings.append(f"{time.perf_counter() - t0:7.1f} s  {c.page}:{c.line}  jaxplace {shlex.join(argv)}")
            assert rc == 0, f"{c.page}:{c.line}: {c.text}\n  ran as: jaxplace {shlex.join(argv)}\n{printed.err}"
        missing = outputs_missing(argv, tmp_path)
        assert not missing, f"{c.page}:{c.line}: {c.text} did not write {missing}"
        if c.output:
            said = " ".join((printed.out + printed.err).split())
            assert c.output in said, f"{c.page}:{c.line}: printed {said!r}, the page says {c.output!r}"
        RAN.setdefault(key, (tmp_path, f"{c.page}:{c.line}"))
    print("", *timings, sep="\n")  # what each command cost (pytest -rP shows it)
