"""``-h/--help`` of the node executables, generated from each node's parameter table.

ROS 2 nodes read their own options before ``--ros-args``; ``-h``/``--help`` there asks for
this text.  It is built from the node's ``PARAMETERS`` table (name → ``(default,
description)``, the type from the default, as ``declare_parameter`` infers it) and a list
of the topics the node reads and writes, and printed without initialising the middleware
(no DDS participant, no plant or monitor loaded).
"""
from __future__ import annotations

import importlib
import shutil
import sys
import textwrap
from typing import Any, Iterable, Mapping, Sequence

__all__ = ["help_requested", "parameter_type", "format_help", "NODE_HELP", "node_help", "help_or_none"]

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


#: What ``--help`` says of each kind of node: the module and attribute of its parameter
#: table, a summary, and the topics (parameter names or sentences).  The tables live with
#: the nodes; importing them loads neither the middleware nor a plant or monitor.
NODE_HELP = {
    "observer": {
        "table": ("fdi_monitor.pipeline.config", "PARAMETERS"),
        "summary": "The observer node: runs the monitor of `monitor_file` on every sample of the "
                   "measurement and input topics (paired by stamp) and publishes the output "
                   "estimate, the residual, the fault estimate, the evaluated residual and "
                   "diagnostics (OK/WARN/ERROR/STALE per fault channel). Parameters that are not "
                   "declared are rejected (exit 2).",
        "subscribes": ["measurement_topic", "input_topic"],
        "publishes": ["estimate_topic", "residual_topic", "fault_topic", "evaluation_topic",
                      "diagnostics_topic"],
    },
    "simulator": {
        "table": ("fdi_monitor.pipeline.simulation", "PARAMETERS"),
        "summary": "The simulator node: streams a registered plant at its sample rate (stamps are "
                   "simulated time from t = 0, paced to the wall clock by realtime_factor), with "
                   "the fault scenario of `faults`. Parameters that are not declared are "
                   "rejected (exit 2).",
        "publishes": ["measurement_topic", "input_topic", "truth_output_topic", "truth_fault_topic"],
    },
    "recorder": {
        "table": ("fdi_monitor.nodes.recorder", "RecorderNode.PARAMETERS"),
        "summary": "The recorder node: records topics into a rosbag2-compatible MCAP bag "
                   "(and, optionally, fault-triggered snapshot bags). Stops on SIGINT/SIGTERM "
                   "or after max_duration.",
        "subscribes": ["the topics selected by `topics` / `topic_regex` / `exclude_regex` "
                       "(every topic when both are empty), as they appear in the graph",
                       "snapshot.diagnostics_topic"],
    },
    "bag_player": {
        "table": ("fdi_monitor.nodes.player", "BagPlayer.PARAMETERS"),
        "summary": "The bag player node: publishes the messages of a recorded bag with their "
                   "recorded timing (scaled by `rate`) and QoS.",
        "positional": "[BAG]",
        "publishes": ["the bag's topics (all, or those selected by `topics` / `topic_regex`)"],
    },
    "smoke_talker": {
        "table": ("fdi_monitor.nodes.smoke", "TALKER_PARAMETERS"),
        "summary": "Smoke test of the middleware: sends `count` stamped vectors with "
                   "deterministic values that smoke_listener checks.",
        "publishes": ["topic"],
    },
    "smoke_listener": {
        "table": ("fdi_monitor.nodes.smoke", "LISTENER_PARAMETERS"),
        "summary": "Smoke test of the middleware: receives smoke_talker's vectors and checks "
                   "that every one arrived, in order, with the values sent (exit 0 when so).",
        "subscribes": ["topic"],
    },
}


def _table(kind: str) -> dict:
    module, attr = NODE_HELP[kind]["table"]
    obj = importlib.import_module(module)
    for part in attr.split("."):
        obj = getattr(obj, part)
    return obj


def node_help(executable: str, kind: str, plant: str | None = None) -> str:
    """The ``--help`` text of ``executable``, a node of ``kind`` (a key of :data:`NODE_HELP`)
    with the preset of the registered ``plant`` (None: the generic defaults)."""
    info = NODE_HELP[kind]
    defaults = None
    summary = info["summary"]
    if plant is not None:
        from fdi_monitor.plants import get_plant

        spec = get_plant(plant)
        defaults = spec.observer_parameters if kind == "observer" else spec.simulator_parameters
        summary = f"{kind.capitalize()} of the registered plant `{plant}` (its preset gives the defaults below). {summary}"
    return format_help(executable, summary, _table(kind), defaults=defaults,
                       publishes=info.get("publishes", ()), subscribes=info.get("subscribes", ()),
                       positional=info.get("positional", ""))


def help_or_none(argv, executable: str, kind: str, plant: str | None = None) -> int | None:
    """Print the help and return 0 when ``-h/--help`` is among the node's own arguments."""
    argv = list(sys.argv if argv is None else argv)
    if not help_requested(argv):
        return None
    sys.stdout.write(node_help(executable, kind, plant))
    sys.stdout.flush()
    return 0
