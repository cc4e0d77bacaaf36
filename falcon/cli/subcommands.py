"""The shared shape of the argparse CLIs (``falcon-data``, ``falcon-report``).

Each subcommand lives in a module that defines ``register(subparsers)``: it adds
its parser and sets ``func`` to a callable taking the parsed args and returning
an exit code. Bad input (:class:`~falcon.errors.FalconInputError`) prints one
line and exits with code 2.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence

from falcon.errors import FalconInputError


def build_parser(prog: str, description: str, modules: Sequence[str]) -> argparse.ArgumentParser:
    """A parser with one subcommand per module of ``modules``, in that order."""
    parser = argparse.ArgumentParser(prog=prog, description=description)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in modules:
        importlib.import_module(name).register(sub)
    return parser


def run(parser: argparse.ArgumentParser, argv: list[str] | None = None) -> int:
    """Parse ``argv`` and run the chosen subcommand; bad input exits 2 with one line."""
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except FalconInputError as err:
        print(f"{parser.prog} {args.command}: error: {err}", file=sys.stderr)
        return 2
