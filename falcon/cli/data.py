"""``falcon-data``: scene, episode and dataset tools.

Each subcommand lives in its own module under ``falcon/cli/`` that defines
``register(subparsers)``; it adds its parser and sets ``func`` to a callable
taking the parsed args and returning an exit code.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from falcon.errors import FalconInputError

# Modules that contribute subcommands, in the order they appear in --help.
SUBCOMMAND_MODULES: list[str] = [
    "falcon.cli.data_scenes",
    "falcon.cli.data_episodes",
    "falcon.cli.data_crowd",
    "falcon.cli.data_render",
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="falcon-data", description="Scenes, episodes and datasets for Falcon.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in SUBCOMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except FalconInputError as err:
        print(f"falcon-data {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
