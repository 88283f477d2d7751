"""The ``fdi-monitor`` command: work without ROS (identify, design, reproduce, demo, ...).

Subcommands are discovered from the modules of :mod:`fdi_monitor.commands`; each module
exposes ``register(subparsers)`` that adds one or more sub-parsers whose ``func`` attribute
receives the parsed arguments and returns an exit code.  Keeping one module per
subcommand lets each feature own its command line without editing a shared file.
"""
from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

from fdi_monitor import __version__


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="fdi-monitor",
        description="Observer-based fault detection and isolation: DFIM drive and satellite attitude.",
    )
    parser.add_argument("--version", action="version", version=f"fdi-monitor {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    from fdi_monitor import commands

    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"{commands.__name__}.{info.name}")
        module.register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
