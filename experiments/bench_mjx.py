"""Benchmark: the MJX robot base (``jaxplace.sim.mjx_dynamics``) against C MuJoCo, and
the closed loop with MJX robots against kinematic ones, in the same run.

1. **Robot steps per second.** A batch of bases (the model of ``sim.base_model`` with
   the default settings written in as the backend does, ``mjx_dynamics.mjx_model``)
   stepped ``--steps`` times by ``mjx.step`` under ``vmap`` in one jitted
   ``lax.scan``, each base under its own constant command; against C MuJoCo stepping
   the same model (compiled with the same values) from the same states under the same
   commands with ``mujoco.rollout`` on every CPU core (one thread per core;
   ``--c-steps`` steps per call, since rollout returns every state). A "robot step"
   is one physics step (``h = dt / base_substeps``). Also the backend's whole step
   as the closed loop takes it (``dynamics.step``: the path tracker on a home's
   tables plus ``base_substeps`` physics steps), per loop step and per physics step.
2. **The closed loop.** ``sim.driver.simulate`` on the built-in homes, every
   approach, with the kinematic and the MJX robots on the same trajectories:
   trajectory-steps per second (trajectories x loop steps / seconds; each step moves
   6 robots, one per approach), the second call of each (compiled).

Usage::

    python experiments/bench_mjx.py --out experiments/results/bench_mjx_cpu.json       # CPU (small)
    python experiments/bench_mjx.py --batches 1024,8192,32768 --steps 1000 --c-steps 100 \\
        --trajectories 16384 --chunk 16384 --max-time 600 --out experiments/results/bench_mjx_h100.json   # GPU

Medians of ``--repeat`` timed calls after a warm-up call, the calls of the things
compared interleaved round by round, and each ratio the median of the rounds'
ratios (so that a shared machine's drifting load slows both sides alike; the load
average is recorded). Prints Markdown tables; ``--out`` writes JSON.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import statistics
import sys
import time
import warnings

from machine import load_average, record


def timed(fns, repeat: int, warm: bool = True) -> tuple[list[float], list[float]]:
    """Median seconds of ``repeat`` calls of each of ``fns`` (after a warm-up call of
    each), the calls interleaved round by round so that a machine whose load drifts
    slows every one alike; and the median over rounds of each one's time over the
    first one's (the ratio measured under the same load)."""
    if warm:
        for fn in fns:
            fn()
    times = [[] for _ in fns]
    for _ in range(repeat):
        for t, fn in zip(times, fns):
            t0 = time.perf_counter()
            fn()
            t.append(time.perf_counter() - t0)
    ratios = [statistics.median(a / b for a, b in zip(t, times[0])) for t in times]
    return [statistics.median(t) for t in times], ratios


def physics(batches, steps, c_steps, repeat, seed):
    import jax
    import jax.numpy as jnp
    import mujoco
    import numpy as np
    from mujoco import rollout

    from jaxplace.sim import mjx_dynamics
    from jaxplace.sim.base_model import base_model
    from jaxplace.sim.settings import SimParams, SimStatic

    static = SimStatic()
    h = static.dt / static.base_substeps
    sim = SimParams()
    mx = mjx_dynamics.mjx_model(sim.as_arrays(), h)
    m = base_model(sim, timestep=h)
    threads = os.cpu_count() or 1
    datas = [mujoco.MjData(m) for _ in range(threads)]
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    nstate = mujoco.mj_stateSize(m, spec)

    @functools.partial(jax.jit, static_argnums=3)
    def mjx_run(qpos, qvel, ctrl, n):
        def body(c, _):
            q, v = jax.vmap(lambda q, v, u: mjx_dynamics.physics_step(mx, q, v, u))(c[0], c[1], ctrl)
            return (q, v), None

        return jax.lax.scan(body, (qpos, qvel), None, length=n)[0]

    rows = []
    rng = np.random.default_rng(seed)
    d = mujoco.MjData(m)
    state0 = np.empty(nstate)
    mujoco.mj_getState(m, d, state0, spec)
    with rollout.Rollout(nthread=threads) as pool:
        for b in batches:
            # commands within the force limits (saturated, MJX and C MuJoCo differ: tests/sim/test_mjx.py)
            ctrl = rng.uniform(-0.3, 0.3, (b, 3)).astype(np.float32)
            zero = jnp.zeros((b, 3), jnp.float32)
            args = (zero, zero, jnp.asarray(ctrl))
            # C MuJoCo: the same states and commands, every core
            init = np.tile(state0, (b, 1))
            control = ctrl.astype(np.float64)[:, None, :]
            out = np.empty((b, c_steps, nstate))
            (t_mjx, t_c), (_, c_over_mjx) = timed(
                [
                    lambda args=args: jax.block_until_ready(mjx_run(*args, steps)),
                    lambda: pool.rollout(m, datas, init, control, nstep=c_steps, state=out),
                ],
                repeat,
            )
            q_mjx = np.asarray(mjx_run(*args, c_steps)[0])
            q_c = out[:, -1, 1:4]  # FULLPHYSICS state: time, qpos, qvel, ...
            mjx_rate = b * steps / t_mjx
            c_rate = b * c_steps / t_c
            rows.append(
                {
                    "batch": b,
                    "mjx_steps": steps,
                    "mjx_seconds": round(t_mjx, 4),
                    "mjx_robot_steps_per_s": round(mjx_rate),
                    "c_steps": c_steps,
                    "c_threads": threads,
                    "c_seconds": round(t_c, 4),
                    "c_robot_steps_per_s": round(c_rate),
                    "mjx_over_c": round(steps / c_steps * c_over_mjx, 3),  # per round, then the median
                    "max_abs_qpos_difference_after_c_steps": float(np.abs(q_c - q_mjx).max()),
                }
            )
            print(json.dumps(rows[-1]), flush=True)
    return rows


def backend(batches, steps, repeat, seed):
    """The backend's step as the loop takes it, on home_0's tables."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from jaxplace.envs import load_builtin
    from jaxplace.sim.dynamics import BACKENDS
    from jaxplace.sim.settings import SimParams, SimStatic
    from jaxplace.sim.world import build_world, env_world

    dyn = BACKENDS["mjx"]
    static = SimStatic()
    env = load_builtin("home_0")
    world, _ = build_world([env])
    w = env_world(world, 0)
    sim = SimParams().as_arrays()
    cells = np.argwhere(env.free).astype(np.int32)

    @jax.jit
    def run(starts, targets):
        def one(start, target):
            def body(s, _):
                return dyn.step(sim, s, target, w, sim.robot_speed, static)[0], None

            return jax.lax.scan(body, dyn.init(sim, start, w), None, length=steps)[0].qpos

        return jax.vmap(one)(starts, targets)

    rows = []
    rng = np.random.default_rng(seed)
    for b in batches:
        starts = jnp.asarray(cells[rng.integers(len(cells), size=b)])
        targets = jnp.asarray(cells[rng.integers(len(cells), size=b)])
        (t,), _ = timed([lambda s=starts, g=targets: jax.block_until_ready(run(s, g))], repeat)
        rows.append(
            {
                "batch": b,
                "loop_steps": steps,
                "seconds": round(t, 4),
                "loop_steps_per_s": round(b * steps / t),
                "physics_steps_per_s": round(b * steps * static.base_substeps / t),
            }
        )
        print(json.dumps(rows[-1]), flush=True)
    return rows


def closed_loop(trajectories, chunk, max_time, repeat, seed, substeps):
    import numpy as np

    from jaxplace.evaluation.pipeline import setup
    from jaxplace.sim.driver import simulate
    from jaxplace.sim.dynamics import BACKENDS, KINEMATIC
    from jaxplace.sim.settings import protocol

    proto = protocol({"max_time": max_time})
    su = setup(None, trajectories, seed, protocol=proto)
    steps = trajectories * su.protocol.static.num_steps
    runs = [("kinematic", KINEMATIC, su.protocol)]
    for n in substeps:
        p = su.protocol._replace(static=su.protocol.static._replace(base_substeps=n))
        runs.append((f"mjx (base_substeps {n})", BACKENDS["mjx"], p))
    fns, results, first = [], {}, []
    for name, dyn, p in runs:

        def fn(dyn=dyn, p=p):
            return simulate(p, su.world, su.trajectories, model=su.model, seed=seed, dynamics=dyn, chunk=chunk)

        t0 = time.perf_counter()
        results[name] = fn()  # compiles
        first.append(time.perf_counter() - t0)
        print(f"closed loop, {name}: first call {first[-1]:.1f} s", flush=True)
        fns.append(fn)
    times, ratios = timed(fns, repeat, warm=False)
    rows = [
        {
            "dynamics": name,
            "first_call_s": round(f, 2),
            "seconds": round(t, 3),
            "trajectory_steps_per_s": round(steps / t),
            "slowdown_vs_kinematic": round(q, 3),
        }
        for (name, _, _), f, t, q in zip(runs, first, times, ratios)
    ]
    for name, r in zip(results, rows):
        m = results[name].metrics
        with warnings.catch_warnings():  # an approach without calls: NaN
            warnings.simplefilter("ignore", RuntimeWarning)
            r["mean_time_to_assist_s"] = np.nanmean(np.asarray(m.time_to_assist_s), axis=0).round(3).tolist()
        r["mean_distance_travelled_m"] = np.nanmean(np.asarray(m.distance_travelled_m), axis=0).round(3).tolist()
    return rows, su.protocol.static.num_steps


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--batches", default="1024,8192,32768", help="robot batch sizes (comma-separated)")
    p.add_argument("--steps", type=int, default=100, help="MJX physics steps per timed call")
    p.add_argument("--c-steps", type=int, default=100, help="C MuJoCo rollout steps per timed call")
    p.add_argument("--backend-steps", type=int, default=20, help="loop steps of the backend per timed call")
    p.add_argument("--trajectories", type=int, default=32, help="closed loop: trajectories")
    p.add_argument("--chunk", type=int, default=32, help="closed loop: trajectories per compiled call")
    p.add_argument("--max-time", type=float, default=60.0, help="closed loop: horizon (s)")
    p.add_argument("--substeps", default="4,1", help="closed loop: base_substeps of the MJX runs (comma-separated)")
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--skip", default="", help="parts to skip: physics,backend,loop")
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)

    import contextlib
    import io

    with contextlib.redirect_stdout(io.StringIO()):
        import mujoco
        from mujoco import mjx  # noqa: F401

    batches = [int(x) for x in args.batches.split(",")]
    skip = set(filter(None, args.skip.split(",")))
    rec = {
        **record(),
        "mujoco": mujoco.__version__,
        "args": vars(args),
    }
    if "physics" not in skip:
        rec["physics"] = physics(batches, args.steps, args.c_steps, args.repeat, args.seed)
        print("| batch | MJX robot steps/s | C MuJoCo rollout steps/s (threads) | MJX / C |\n|---|---|---|---|")
        for r in rec["physics"]:
            print(
                f"| {r['batch']:,} | {r['mjx_robot_steps_per_s']:,} | {r['c_robot_steps_per_s']:,} ({r['c_threads']}) "
                f"| {r['mjx_over_c']:.2f}x |"
            )
        save(rec, args.out)
    if "backend" not in skip:
        rec["backend"] = backend(batches, args.backend_steps, args.repeat, args.seed)
        print("\n| batch | backend loop steps/s | physics steps/s in it |\n|---|---|---|")
        for r in rec["backend"]:
            print(f"| {r['batch']:,} | {r['loop_steps_per_s']:,} | {r['physics_steps_per_s']:,} |")
        save(rec, args.out)
    if "loop" not in skip:
        substeps = [int(x) for x in args.substeps.split(",") if x]
        rows, n_steps = closed_loop(args.trajectories, args.chunk, args.max_time, args.repeat, args.seed, substeps)
        rec["closed_loop"] = {"trajectories": args.trajectories, "steps_per_trajectory": n_steps, "runs": rows}
        print(
            f"\n{args.trajectories} trajectories x {n_steps} steps x 6 approaches\n\n"
            "| dynamics | trajectory-steps/s | slower than kinematic |\n|---|---|---|"
        )
        for r in rows:
            print(f"| {r['dynamics']} | {r['trajectory_steps_per_s']:,} | {r['slowdown_vs_kinematic']:.2f}x |")
    save(rec, args.out)
    return 0


def save(rec: dict, out) -> None:
    """Write what is measured so far (after every part, so that a run cut short by a
    time limit keeps its finished parts), atomically (a kill mid-write leaves the
    previous file)."""
    if out:
        from jaxplace.formats.files import write_file

        write_file(out, json.dumps({**rec, "load_average_at_end": load_average()}, indent=1) + "\n", parents=True)


if __name__ == "__main__":
    sys.exit(main())
