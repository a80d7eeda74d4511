"""``jaxplace plan FILE [--out OUT] [--params FILE] [--next-model FILE] [--devices N] [--allow-outside-maps]``.

Plans every scenario of a scenario file (``formats.scenario``) in batches, sharded
over the local devices (``evaluation.planning.plan_scenarios``); writes JSON
``{"results": [...], "devices": [...]}`` to OUT or stdout. With a next-object model
(``--next-model FILE``, the ``next_model`` that ``--params`` names, or a scenario's
own ``next_model``, which wins) every result also names its model (``next_model``, an
index into ``next_models``: each model's path and digest, ``formats.next_model.record``). ``map_file`` paths must
stay inside FILE's folder unless ``--allow-outside-maps``. ``plan`` never imports
matplotlib or MuJoCo.
"""

from __future__ import annotations

import json
import sys

from jaxplace.cli import args as cli_args


def add_parser(subparsers):
    p = subparsers.add_parser("plan", help="plan every scenario of a scenario file (JSON) in one batch")
    p.add_argument("file", metavar="FILE", help='scenario file: one scenario or {"scenarios": [...]}')
    p.add_argument("--out", metavar="OUT", help="write the results here instead of stdout")
    p.add_argument(
        "--allow-outside-maps",
        action="store_true",
        help="read map_file paths outside the scenario file's folder (absolute, '..', symlinks)",
    )
    p.add_argument(
        "--params",
        metavar="FILE",
        help="planner parameters every scenario starts from (keys of a scenario's 'params', e.g. jaxplace "
        "tune's params.json); a scenario's own 'params' win",
    )
    cli_args.add_next_model(p, "for every scenario without a next_model of its own, each of whose environments must be its home")
    cli_args.add_devices(p, "the scenarios")
    cli_args.add_quiet(p, "no progress bar (shown when the scenarios are planned in chunks)")
    p.set_defaults(func=run)
    return p


def format_results(results: list[dict], devices: list[str] | None = None, next_models: list[dict] | None = None) -> str:
    """``{"results": [...], "devices": [...]}`` with one scenario per line (strict JSON:
    no NaN); ``devices``: the devices the plans ran on (left out if None);
    ``next_models``: the records of the models the results name (left out if none)."""
    tail = "" if devices is None else ',\n "devices": ' + json.dumps(devices)
    if next_models:
        tail += ',\n "next_models": ' + json.dumps(next_models, allow_nan=False)
    if not results:
        return '{"results": []' + tail + "}\n"
    lines = ",\n".join("  " + json.dumps(r, allow_nan=False) for r in results)
    return '{"results": [\n' + lines + "\n]" + tail + "}\n"


def run(args) -> int:
    """The ``plan`` command: returns the exit status (errors raise ``InputError``)."""
    from jaxplace.base import devices
    from jaxplace.evaluation import inputs
    from jaxplace.evaluation.planning import next_models, plan_scenarios
    from jaxplace.formats.files import check_output_file, write_file
    from jaxplace.formats.next_model import record
    from jaxplace.formats.scenario import load_scenarios, with_next_model

    if args.out is not None:
        check_output_file(args.out)
    mesh = devices.mesh_for(args.devices)
    params, model = (None, None) if args.params is None else inputs.params_with_model(args.params)
    if args.next_model is not None:  # wins over the one --params names
        model = inputs.next_model(args.next_model)
    flag = "--next-model" if args.next_model is not None else "--params next_model"
    scenarios = load_scenarios(args.file, params, allow_outside=args.allow_outside_maps)
    scenarios = with_next_model(scenarios, model, flag)
    bars = []

    def progress(done: int, total: int) -> None:
        """A bar once the work turns out to be chunked (a first chunk done, more to come)."""
        if not bars and done < total and not args.quiet:
            from tqdm import tqdm

            bars.append(tqdm(total=total, desc="planning", unit="scenario", file=sys.stderr))
        if bars:
            bars[0].update(done - bars[0].n)

    try:
        results = plan_scenarios(scenarios, mesh=mesh, progress=progress)
    finally:
        for b in bars:
            b.close()
    text = format_results(results, devices.describe(mesh), [record(f) for f in next_models(scenarios)])
    if args.out is not None:
        write_file(args.out, text)
    else:
        sys.stdout.write(text)
        sys.stdout.flush()
    return 0


__all__ = ["add_parser", "format_results", "run"]
