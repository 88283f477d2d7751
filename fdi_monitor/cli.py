"""The ``fdi-monitor`` command: work without ROS (identify, design, reproduce, demo, ...).

Subcommands are discovered from the modules of :mod:`fdi_monitor.commands`; each module
exposes ``register(subparsers)`` that adds one or more sub-parsers whose ``func`` attribute
receives the parsed arguments and returns an exit code.  Keeping one module per
subcommand lets each feature own its command line without editing a shared file.

This module is the one place where a mistake of the user becomes one line on stderr and
exit code 2 (:func:`user_error_message`): a path that is not a bag or does not exist, an
output that exists already, a bad monitor or parameters file, a malformed ``--ros-args``.
``--debug`` (or ``FDI_MONITOR_DEBUG=1``) shows the traceback instead.  A closed stdout
(``fdi-monitor bag-info BAG | head -4``) ends the command quietly.
"""
from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import re
import sys

from fdi_monitor import __version__


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="fdi-monitor",
        description="Observer-based fault detection and isolation: DFIM drive and satellite attitude.",
    )
    parser.add_argument("--version", action="version", version=f"fdi-monitor {__version__}")
    parser.add_argument("--debug", action="store_true",
                        help="show the full traceback of an error (also FDI_MONITOR_DEBUG=1)")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    from fdi_monitor import commands

    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"{commands.__name__}.{info.name}")
        module.register(subparsers)
    # the descriptions are the modules' docstrings: show them as plain text, line breaks kept
    for sub in subparsers.choices.values():
        sub.formatter_class = argparse.RawDescriptionHelpFormatter
        try:  # `fdi-monitor replay ... --debug` as well as `fdi-monitor --debug replay ...`
            sub.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                             help="show the full traceback of an error")
        except argparse.ArgumentError:
            pass
        sub.description = plain_text(sub.description)
        for action in sub._actions:
            if isinstance(action.help, str):
                action.help = plain_text(action.help)
    for action in subparsers._choices_actions:
        action.help = plain_text(action.help)
    return parser


_ROLE = re.compile(r":(?:mod|func|class|meth|data|attr|obj|exc):`~?([^`<]*?)(?:\s*<[^>]*>)?`")


def plain_text(text: str | None) -> str | None:
    """reST of a docstring as a terminal shows it: ``literal`` → literal, :func:`~a.b` → b,
    a trailing ``::`` → ``:``."""
    if not text:
        return text
    text = _ROLE.sub(lambda m: m.group(1).rsplit(".", 1)[-1] if m.group(0).count("~") else m.group(1), text)
    text = re.sub(r"``([^`]+)``", r"\1", text)
    text = re.sub(r"(?<=\S)::(\s*\n)", r":\1", text)
    text = re.sub(r"(?m)^(\s*)::\s*$", "", text)
    return text


def debug_enabled(argv: list[str] | None = None) -> bool:
    """``--debug`` among the arguments or ``FDI_MONITOR_DEBUG`` set to a true value."""
    if os.environ.get("FDI_MONITOR_DEBUG", "").strip().lower() not in ("", "0", "false", "no"):
        return True
    return "--debug" in (sys.argv[1:] if argv is None else argv)


def user_error_message(exc: BaseException) -> str | None:
    """The one-line message of an error the user can fix, or None for a programming error.

    User errors are the project's own (:class:`~fdi_monitor.bag.BagError`,
    :class:`~fdi_monitor.monitor.MonitorFileError`, ``--ros-args`` and parameter errors:
    all ``ValueError``), ``ValueError`` raised at a boundary, files that do not exist or
    exist already (``OSError``), invalid YAML, and a ``KeyError`` whose message is a
    sentence (a registry naming the known entries).
    """
    try:
        import yaml

        yaml_error: tuple[type[BaseException], ...] = (yaml.YAMLError,)
    except ImportError:  # pragma: no cover - PyYAML is a dependency
        yaml_error = ()
    if isinstance(exc, OSError) and not isinstance(exc, ValueError):
        if exc.filename is not None and exc.strerror:
            return f"{exc.filename}: {exc.strerror}"
        return str(exc) or type(exc).__name__
    if isinstance(exc, KeyError):
        # a registry's "unknown plant 'x'; known: ..." is a sentence; a bare missing key
        # (KeyError('foo')) is a bug and keeps its traceback
        text = str(exc.args[0]) if exc.args else ""
        return text if " " in text.strip() else None
    if isinstance(exc, (ValueError,) + yaml_error):
        text = " ".join(str(exc).split())   # one line, whatever the message held
        return text or type(exc).__name__
    return None


def _quiet_stdout() -> None:
    """After a broken pipe: point stdout at /dev/null so the interpreter's final flush
    does not raise again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    debug = debug_enabled(argv) or bool(getattr(args, "debug", False))
    try:
        return int(args.func(args) or 0)
    except BrokenPipeError:
        # the reader of our stdout has gone (`| head`): what it wanted, it has
        _quiet_stdout()
        return 0
    except KeyboardInterrupt:
        print(f"fdi-monitor {args.command}: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # noqa: BLE001 - the one place errors become exit codes
        message = user_error_message(exc)
        if debug or message is None:
            raise
        print(f"fdi-monitor {args.command}: error: {message}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
