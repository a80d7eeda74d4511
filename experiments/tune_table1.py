"""Where tuned parameters help: the exact closed loop with SPEC's and with tuned
parameters (``jaxplace tune``'s ``params.json``) on held-out data, per environment
and per trajectory, with paired t-tests.

    python experiments/tune_table1.py --params experiments/results/tune_generated/params.json \\
        --out experiments/results/tune_generated_per_home
    python experiments/tune_table1.py --params experiments/results/tune_real/params.json \\
        --envs mitlab1 --trajectories real --out experiments/results/tune_real_per_week

Default: the 8 built-in homes, 540 trajectories, seed 0 (the trajectories of the
Table I of docs/table1.md).
"""

from __future__ import annotations

import argparse
import csv
import io
import json

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--params", required=True, help="a params.json of jaxplace tune")
    ap.add_argument("--envs", default=None)
    ap.add_argument("--trajectories", default="540")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", required=True)
    args = ap.parse_args(argv)

    from jaxplace.evaluation import pipeline, tune
    from jaxplace.evaluation.report import json_safe
    from jaxplace.evaluation.stats import paired_ttest
    from jaxplace.formats.files import write_folder
    from jaxplace.formats.scenario import load_params_file
    from jaxplace.sim.metrics import METRICS

    tuned = {**tune.default_values(), **load_params_file(args.params)}
    spec = "real" if args.trajectories == "real" else int(args.trajectories)
    su = pipeline.setup(args.envs, spec, args.seed)
    defaults = tune.default_values(float(su.envs[0].resolution))
    res = {}
    for name, v in (("default", defaults), ("tuned", tuned)):
        res[name] = tune.exact_metrics(v, su.protocol, su.world, su.model, su.trajectories, args.seed)
    env = np.asarray(su.trajectories.env)
    names = [e.name for e in su.envs]
    per_env = {}
    for e, name in enumerate(names + ["all"]):
        rows = np.arange(len(env)) if name == "all" else np.flatnonzero(env == e)
        entry = {"trajectories": int(rows.size)}
        for m in METRICS:
            a = np.asarray(getattr(res["default"].metrics, m))[rows, 0]
            b = np.asarray(getattr(res["tuned"].metrics, m))[rows, 0]
            tt = paired_ttest(b, a)
            entry[m] = {
                "default": float(np.nanmean(a)),
                "tuned": float(np.nanmean(b)),
                "change": float(np.nanmean(b) / np.nanmean(a) - 1.0),
                "t": tt.t,
                "p": tt.p,
            }
        per_env[name] = entry
    phase = prediction_by_phase(su, defaults, tuned, args.seed)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["trajectory", "environment", "setting", *METRICS, "calls"])
    for i in range(len(env)):
        for name in ("default", "tuned"):
            m = res[name].metrics
            vals = [float(np.asarray(getattr(m, k))[i, 0]) for k in METRICS]
            w.writerow(
                [i, names[env[i]], name, *("" if not np.isfinite(v) else repr(v) for v in vals), int(m.calls[i, 0])]
            )
    lines = [
        "| environment | trajectories | time until assistance [s] default / tuned (change, p) | "
        "distance travelled [m] default / tuned (change, p) | distance to person [m] default / tuned |",
        "|---|---|---|---|---|",
    ]
    for name, e in per_env.items():
        t, d, p = e["time_to_assist_s"], e["distance_travelled_m"], e["distance_to_person_m"]
        lines.append(
            f"| {name} | {e['trajectories']} | {t['default']:.2f} / {t['tuned']:.2f} ({100 * t['change']:+.1f} %, "
            f"{t['p']:.2g}) | {d['default']:.1f} / {d['tuned']:.1f} ({100 * d['change']:+.1f} %, {d['p']:.2g}) | "
            f"{p['default']:.2f} / {p['tuned']:.2f} |"
        )
    record = {
        "params_file": args.params,
        "default": defaults,
        "tuned": tuned,
        "envs": names,
        "trajectories": su.trajectory_source,
        "seed": args.seed,
        "per_environment": per_env,
        "prediction_by_phase": phase,
    }
    write_folder(
        args.out,
        {
            "per_environment.json": json.dumps(json_safe(record), indent=1) + "\n",
            "per_environment.md": "\n".join(lines) + "\n",
            "per_trajectory.csv": buf.getvalue(),
        },
    )
    print("\n".join(lines))
    print(json.dumps(phase, indent=1))
    return 0


def prediction_by_phase(su, defaults: dict, tuned: dict, seed: int) -> dict:
    """Top-1 / top-3 accuracy of the exact planner's bel^1 for the next object, over
    the planner updates while the person walks and while they dwell (where only the
    prior ``T[last object]`` and a standing person's likelihood are to go on)."""
    import jax
    import jax.numpy as jnp

    from jaxplace.core.planner import plan
    from jaxplace.evaluation import surrogate

    n_max = su.protocol.static.n_max
    n_cand = surrogate.candidate_count(su.world, su.model, range(len(su.envs)))
    ss = surrogate.build_streams(
        su.protocol, su.world, su.model, su.trajectories, seed, range(len(su.envs)), num_candidates=n_cand
    )
    out = {}
    for name, values in (("default", defaults), ("tuned", tuned)):
        params = surrogate.planner_params({k: jnp.float32(v) for k, v in values.items()}, su.protocol.planner)

        @jax.jit
        def beliefs(data, stream, params=params):
            one = lambda o: plan(params, data.scene, data.fields, su.model, o, n_max, data.cand).belief[0]  # noqa: E731
            return jax.vmap(one)(stream.obs)

        rows = {"walking": [0, 0, 0], "dwelling": [0, 0, 0]}  # updates, top-1 hits, top-3 hits
        for e in range(len(su.envs)):
            data = jax.tree_util.tree_map(lambda x, e=e: x[e], ss.data)
            stream = jax.tree_util.tree_map(lambda x, e=e: x[e], ss.stream)
            b = np.asarray(beliefs(data, stream))
            nxt = np.asarray(stream.next_obj)[:, 0]
            ok = np.asarray(stream.active) & (nxt >= 0)
            walk = np.asarray(stream.obs.speed) > 0
            p_true = b[np.arange(len(b)), np.maximum(nxt, 0)]
            rank = (b > p_true[:, None]).sum(axis=1)
            for key, mask in (("walking", ok & walk), ("dwelling", ok & ~walk)):
                rows[key][0] += int(mask.sum())
                rows[key][1] += int((mask & (rank < 1)).sum())
                rows[key][2] += int((mask & (rank < 3)).sum())
        out[name] = {
            k: {"updates": v[0], "top1": v[1] / max(v[0], 1), "top3": v[2] / max(v[0], 1)} for k, v in rows.items()
        }
    return out


if __name__ == "__main__":
    raise SystemExit(main())
