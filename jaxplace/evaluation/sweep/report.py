"""A sweep's rows and tables: ``results.csv``'s rows (``summary_rows``), the table read
back (``read_results``) and the rows of ``results.json``.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np

from jaxplace.evaluation import provenance
from jaxplace.evaluation.sweep.config import RESULTS_CSV, Config, kind
from jaxplace.formats.tables import csv_rows
from jaxplace.sim.metrics import METRICS
from jaxplace.sim.settings import SETTINGS


def csv_header(keys: Sequence[str]) -> list[str]:
    """The columns of ``results.csv``."""
    cols = list(keys) + ["approach"]
    for m in METRICS:
        cols += [f"{m}_mean", f"{m}_std", f"{m}_n"]
    return cols + ["n"]


def format_value(v) -> str:
    """A setting's value as written in the CSV (and matched on resume)."""
    if v is None:
        return ""
    if isinstance(v, int):
        return str(v)
    return repr(float(v))


def _num(x) -> str:
    return "" if x is None else repr(float(x))


def summary_rows(combo: dict, approaches: Sequence[str], metrics: dict) -> list[list[str]]:
    """The CSV rows of one combination from its per-trajectory metrics ``{m: [N, A]}``."""
    rows = []
    head = [format_value(v) for v in combo.values()]
    for a, name in enumerate(approaches):
        row = head + [name]
        for m in METRICS:
            x = np.asarray(metrics[m][:, a], np.float64)
            ok = np.isfinite(x)
            mean = float(x[ok].mean()) if ok.any() else None
            std = float(x[ok].std(ddof=1)) if ok.sum() > 1 else None
            row += [_num(mean), _num(std), str(int(ok.sum()))]
        rows.append(row + [str(len(metrics[METRICS[0]]))])
    return rows


def csv_text(rows) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows(rows)
    return buf.getvalue()


class Table(NamedTuple):
    """``results.csv`` as arrays (``read_results``)."""

    keys: tuple  # the swept settings
    approaches: tuple
    values: dict  # setting -> list of its value per combination (None: eps_d's default)
    mean: dict  # metric -> [C, A] (NaN: undefined)
    std: dict  # metric -> [C, A]
    count: dict  # metric -> [C, A] trajectories where it is defined
    n: np.ndarray  # [C] trajectories simulated


def read_results(out, cfg: Config | None = None) -> Table:
    """``DIR/results.csv`` as a ``Table`` (its combinations in the file's order)."""
    path = Path(out) / RESULTS_CSV
    with open(path, newline="") as f:
        rows = [row for _, row in csv_rows(f, str(path))]
    header, body = rows[0], rows[1:]
    a_col = header.index("approach")
    keys = tuple(header[:a_col])
    approaches = list(dict.fromkeys(r[a_col] for r in body)) if cfg is None else list(cfg.approaches)
    combos = list(dict.fromkeys(tuple(r[:a_col]) for r in body))
    ci = {c: i for i, c in enumerate(combos)}
    ai = {a: i for i, a in enumerate(approaches)}
    shape = (len(combos), len(approaches))
    mean = {m: np.full(shape, np.nan) for m in METRICS}
    std = {m: np.full(shape, np.nan) for m in METRICS}
    count = {m: np.zeros(shape, np.int64) for m in METRICS}
    n = np.zeros(len(combos), np.int64)
    col = {c: i for i, c in enumerate(header)}
    for r in body:
        i, a = ci[tuple(r[:a_col])], ai[r[a_col]]
        for m in METRICS:
            mean[m][i, a] = float(r[col[f"{m}_mean"]]) if r[col[f"{m}_mean"]] else np.nan
            std[m][i, a] = float(r[col[f"{m}_std"]]) if r[col[f"{m}_std"]] else np.nan
            count[m][i, a] = int(r[col[f"{m}_n"]])
        n[i] = int(r[col["n"]])

    def parse(key, text):
        if text == "":
            return None
        return int(text) if key in SETTINGS and SETTINGS[key].type is int else float(text)

    values = {k: [parse(k, c[j]) for c in combos] for j, k in enumerate(keys)}
    return Table(keys, tuple(approaches), values, mean, std, count, n)


def record_rows(table: Table) -> list[dict]:
    out = []
    for i in range(len(table.n)):
        for a, name in enumerate(table.approaches):
            row = {k: table.values[k][i] for k in table.keys}
            row["approach"] = name
            for m in METRICS:
                mean, std = table.mean[m][i, a], table.std[m][i, a]
                row[f"{m}_mean"] = None if np.isnan(mean) else float(mean)
                row[f"{m}_std"] = None if np.isnan(std) else float(std)
                row[f"{m}_n"] = int(table.count[m][i, a])
            row["n"] = int(table.n[i])
            out.append(row)
    return out


def record(cfg: Config, combos: list, protocols: list, table: Table, devices: list[str], training: str, this_run: dict) -> dict:
    """``results.json``: the provenance of the sweep, every combination's settings and
    every row. ``training``: the description of the training sequences."""
    out = {
        **provenance.header("jaxplace sweep", devices),
        "config_file": cfg.file,
        "fingerprint": cfg.fingerprint,
        "config": cfg.to_dict(),
        "kinds": {k: kind(k) for k in cfg.grid},
        "seed": cfg.seed,
        "seeds": provenance.seeds(
            cfg.seed,
            training,
            f"pipeline.setup(trajectories={cfg.trajectories!r}, seed={cfg.seed}) for each group of "
            "static, fields and sampling settings: sampling.make_trajectories (stream 'test') or the replay",
        ),
        "environments": [provenance.environment(e, lab) for e, lab in zip(cfg.envs, cfg.labels)],
        "approaches": list(cfg.approaches),
        "dynamics": cfg.dynamics,
        "metrics": list(METRICS),
        "combinations": [
            {"index": i, "swept": c, "settings": p.to_dict()} for i, (c, p) in enumerate(zip(combos, protocols))
        ],
        "results": record_rows(table),
        "this_run": this_run,
    }
    if cfg.next_model is not None:
        from jaxplace.formats.next_model import record as model_record

        out["next_model"] = model_record(cfg.next_model)
    return out


__all__ = ["Table", "record", "csv_header", "csv_text", "format_value", "read_results", "record_rows", "summary_rows"]
