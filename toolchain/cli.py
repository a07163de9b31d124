"""The single `snn-deploy` command line: one subcommand per pipeline stage."""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from dvs_sim.errors import DataError
from hw_targets.errors import TargetError
from toolchain.errors import ToolchainError

# Only commands that work are listed; each module registers its own subparser.
COMMAND_MODULES: tuple[str, ...] = (
    "toolchain.commands.data",
    "toolchain.commands.train",
    "toolchain.commands.evaluate",
    "toolchain.commands.export",
    "toolchain.commands.simulate",
    "toolchain.commands.baseline",
    "toolchain.commands.report",
    "toolchain.commands.demo",
)

USER_ERRORS = (DataError, TargetError, ToolchainError, FileNotFoundError, FileExistsError, PermissionError)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="snn-deploy",
        description=(
            "Neuromorphic deployment toolchain. The pipeline runs "
            "data -> train -> export (NIR, Loihi, TrueNorth) -> simulate -> report. "
            "Run `snn-deploy <command> --help` for each step."
        ),
    )
    parser.add_argument("--version", action="version", version="snn-deploy 0.1.0")
    sub = parser.add_subparsers(dest="command", metavar="<command>")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except USER_ERRORS as exc:
        print(f"snn-deploy {args.command}: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"snn-deploy {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
