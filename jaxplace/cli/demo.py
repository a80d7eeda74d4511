"""``jaxplace demo [--out PNG]``: one plan on the built-in apartment, drawn like Fig. 3 (``jaxplace.demo``)."""

from __future__ import annotations


def add_parser(subparsers):
    p = subparsers.add_parser("demo", help="plan on the built-in apartment and write a figure like the paper's Fig. 3")
    p.add_argument("--out", metavar="PNG", help="where to write the figure")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    from jaxplace.demo import run_demo

    summary = run_demo(args.out) if args.out else run_demo()
    if summary:
        print(summary)
    return 0


__all__ = ["add_parser", "run"]
