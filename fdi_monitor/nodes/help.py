"""``-h/--help`` of the node executables, generated from each node's parameter table.

ROS 2 nodes read their own options before ``--ros-args``; ``-h``/``--help`` there asks for
this text.  It is built from the node's ``PARAMETERS`` table (name → ``(default,
description)``, the type from the default, as ``declare_parameter`` infers it) and a list
of the topics the node reads and writes, and printed without initialising the middleware
(no DDS participant, no plant or monitor loaded).
"""
from __future__ import annotations

import shutil
import textwrap
from typing import Any, Iterable, Mapping, Sequence

__all__ = ["help_requested", "parameter_type", "format_help"]

HELP_FLAGS = ("-h", "--help")


def help_requested(argv: Sequence[str]) -> bool:
    """True when ``-h``/``--help`` is among the node's own arguments (``argv[1:]`` before
    ``--ros-args``); after ``--ros-args`` they belong to ROS and are left alone."""
    own = list(argv[1:])
    if "--ros-args" in own:
        own = own[:own.index("--ros-args")]
    return any(a in HELP_FLAGS for a in own)


def parameter_type(default: Any) -> str:
    """The ROS 2 parameter type a default declares: ``bool``, ``integer``, ``double``,
    ``string`` or ``<type>_array`` (``string_array`` for an empty list)."""
    if isinstance(default, bool):
        return "bool"
    if isinstance(default, int):
        return "integer"
    if isinstance(default, float):
        return "double"
    if isinstance(default, (list, tuple)):
        return (parameter_type(default[0]) if default else "string") + "_array"
    return "string"


def _format_default(default: Any) -> str:
    if isinstance(default, bool):
        return "true" if default else "false"
    if isinstance(default, str):
        return repr(default) if (default == "" or len(default) <= 60) else repr(default[:57] + "...")
    return repr(default) if not isinstance(default, (list, tuple)) else "[" + ", ".join(
        _format_default(v) for v in default) + "]"


def format_help(executable: str, summary: str, parameters: Mapping[str, tuple[Any, str]],
                defaults: Mapping[str, Any] | None = None,
                publishes: Iterable[str] = (), subscribes: Iterable[str] = (),
                positional: str = "") -> str:
    """The help text of one executable.

    Parameters
    ----------
    executable : str
        Name the user typed (``dfim_observer``).
    summary : str
        What the node does, one paragraph.
    parameters : mapping
        The node's table, name → ``(default, description)``.
    defaults : mapping, optional
        Values that override the table's defaults (a plant's preset).
    publishes, subscribes : iterable of str
        Topics: a parameter name of the table (shown with its value) or a plain sentence.
    positional : str, optional
        Usage of positional arguments before ``--ros-args`` (``"[BAG]"``).

    Returns
    -------
    str
        Usage, description, parameters (name, type, default, description) and topics.
    """
    width = max(60, min(100, shutil.get_terminal_size((100, 24)).columns))
    values = {name: (defaults or {}).get(name, d) for name, (d, _) in parameters.items()}
    lines = [f"usage: {executable} [-h] {positional + ' ' if positional else ''}"
             "[--ros-args [-p NAME:=VALUE]... [--params-file FILE] [-r FROM:=TO]...]", ""]
    lines += textwrap.wrap(" ".join(summary.split()), width) + [""]
    lines += ["options:", "  -h, --help   show this help and exit (before --ros-args)", ""]
    lines.append("parameters (-p NAME:=VALUE after --ros-args, or a --params-file entry):")
    for name, (_, desc) in parameters.items():
        lines.append(f"  {name} ({parameter_type(values[name])}, default {_format_default(values[name])})")
        lines += textwrap.wrap(" ".join(desc.split()), width, initial_indent=" " * 6,
                               subsequent_indent=" " * 6)
    for title, items in (("publishes", list(publishes)), ("subscribes", list(subscribes))):
        if not items:
            continue
        lines += ["", f"topics it {title}:"]
        for item in items:
            if item in parameters:
                lines.append(f"  {values[item] or '(empty)'}   (parameter {item})")
            else:
                lines += textwrap.wrap(item, width, initial_indent="  ", subsequent_indent="    ")
    return "\n".join(lines) + "\n"
