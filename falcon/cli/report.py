"""``falcon-report``: tables and figures from training and evaluation runs.

Each subcommand lives in a module that defines ``register(subparsers)``; it
adds its parser and sets ``func`` to a callable taking the parsed args and
returning an exit code. Add a module to :data:`SUBCOMMAND_MODULES` to add a
subcommand::

    falcon-report ablation multirun/2026-12-13_10-00-00   # SPEC Table II + SPL curve
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from falcon.errors import FalconInputError

# Modules that contribute subcommands, in the order they appear in --help.
SUBCOMMAND_MODULES: list[str] = [
    "falcon.reporting.ablation",
    "falcon.reporting.table",
    "falcon.reporting.plots",
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="falcon-report", description="Tables and figures from Falcon runs.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in SUBCOMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Console entry point (``falcon-report = falcon.cli.report:main``)."""
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except FalconInputError as err:
        print(f"falcon-report {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
