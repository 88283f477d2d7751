"""ROS 2 command-line conventions, names and parameter values for the DDS backend.

Implements what a user types after ``--ros-args`` (rcl conventions):

* ``-p name:=value`` / ``--param``: value parsed as YAML (``2`` int, ``2.0`` float,
  ``true`` bool, ``[1, 2]`` int list, ``"'2'"`` string); ``node:name:=value`` targets one node;
* ``--params-file file.yaml``: ``<node>: {ros__parameters: {...}}`` with nested groups
  flattened with ``.``; node keys may be ``/ns/name``, ``name`` (root namespace), ``/**``
  (every node), ``/**/name``, ``*`` (one token);
* ``-r old:=new`` / ``--remap``: topic remapping (names expanded in the node's namespace);
  ``-r __node:=name`` and ``-r __ns:=/ns`` rename / re-namespace; ``node:old:=new`` targets one
  node (by its original name);
* ``--log-level LEVEL`` or ``--log-level name:=LEVEL``; ``--enclave`` is accepted and ignored.

Precedence (what a node sees for one parameter): command line > parameter files >
declared default; within one source a node-specific entry beats a wildcard one and a later
entry beats an earlier one.  This is the documented ROS 2 rule ("command line over file");
real rcl merges both into one structure, see docs/runtime.md for the corner case.

Name rules follow ``rcl_expand_topic_name`` / ``rmw_validate_*``: ``~`` is the node's fully
qualified name, relative names are prefixed with the namespace, ``{node}`` and ``{ns}`` are
substituted; tokens are ``[A-Za-z_][A-Za-z0-9_]*`` (topic tokens may start with a digit only
after the first one, as in rcl).
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

from fdi_monitor.yamlsafe import ConfigFileError, safe_load_yaml, safe_load_yaml_text

__all__ = ["RosArgsError", "NameError_", "ParameterError", "RosArgs", "parse_ros_args",
           "expand_topic_name", "validate_node_name", "normalize_namespace", "node_pattern_matches",
           "parse_param_value", "load_params_file", "flatten_parameters", "parameter_type_of",
           "coerce_parameter_value"]


class RosArgsError(ValueError):
    """A malformed ``--ros-args`` section (names the offending argument)."""


class NameError_(ValueError):  # noqa: N801 (avoid shadowing the builtin NameError)
    """An invalid ROS node name, namespace or topic name."""


class ParameterError(ValueError):
    """An unknown parameter, or a value of the wrong type (names the parameter and node)."""


_TOKEN = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_TOPIC_TOKEN = re.compile(r"^[A-Za-z0-9_]+$")


# ------------------------------------------------------------------ names
def validate_node_name(name: str) -> str:
    """Return ``name`` if it is a valid ROS node name, else raise :class:`NameError_`."""
    if not isinstance(name, str) or not _TOKEN.match(name):
        raise NameError_(f"node name {name!r}: must be non-empty, [A-Za-z0-9_] only, "
                         "and not start with a digit")
    if len(name) > 255:
        raise NameError_(f"node name {name!r}: longer than 255 characters")
    return name


def normalize_namespace(namespace: str) -> str:
    """``""``/``"/"`` → ``"/"``; ``"ns"`` → ``"/ns"``; validate tokens."""
    if namespace is None:
        namespace = ""
    if not isinstance(namespace, str):
        raise NameError_(f"namespace {namespace!r}: expected a str")
    ns = namespace.strip()
    if ns in ("", "/"):
        return "/"
    if not ns.startswith("/"):
        ns = "/" + ns
    if ns.endswith("/"):
        raise NameError_(f"namespace {namespace!r}: must not end with '/'")
    for token in ns[1:].split("/"):
        if not _TOKEN.match(token):
            raise NameError_(f"namespace {namespace!r}: invalid token {token!r} "
                             "([A-Za-z0-9_], not starting with a digit)")
    return ns


def fully_qualified_node_name(namespace: str, name: str) -> str:
    ns = normalize_namespace(namespace)
    return ("" if ns == "/" else ns) + "/" + name


def expand_topic_name(topic: str, node_name: str, namespace: str) -> str:
    """Fully qualified topic name (``rcl_expand_topic_name`` rules) and validation."""
    if not isinstance(topic, str) or not topic:
        raise NameError_(f"topic name {topic!r}: must be a non-empty str")
    ns = normalize_namespace(namespace)
    fq_node = fully_qualified_node_name(ns, node_name)
    name = topic.replace("{node}", node_name).replace("{ns}", ns).replace("{namespace}", ns)
    if name.startswith("~"):
        if name == "~":
            name = fq_node
        elif name.startswith("~/"):
            name = fq_node + name[1:]
        else:
            raise NameError_(f"topic name {topic!r}: '~' must be followed by '/' or nothing")
    elif not name.startswith("/"):
        name = ("" if ns == "/" else ns) + "/" + name
    if "{" in name or "}" in name:
        raise NameError_(f"topic name {topic!r}: unknown substitution (only {{node}}, {{ns}})")
    if name != "/" and name.endswith("/"):
        raise NameError_(f"topic name {topic!r}: must not end with '/'")
    tokens = name[1:].split("/")
    for i, token in enumerate(tokens):
        if not token:
            raise NameError_(f"topic name {topic!r}: empty token ('//')")
        if not _TOPIC_TOKEN.match(token) or (i == 0 and token[0].isdigit()):
            raise NameError_(f"topic name {topic!r}: invalid token {token!r}")
    return name


def node_pattern_matches(pattern: str, fq_node_name: str) -> bool:
    """Does a parameter-file node key match a fully qualified node name?

    ``/**`` matches every node, ``/**/name`` a node ``name`` in any namespace, ``*`` one token;
    a key without a leading ``/`` is taken as absolute (rcl prepends ``/``).
    """
    key = pattern if pattern.startswith("/") else "/" + pattern
    regex = ""
    for token in key[1:].split("/"):
        if token == "**":
            regex += r"(?:/[^/]+)*"
        else:
            regex += "/" + "[^/]+".join(re.escape(part) for part in token.split("*"))
    return re.fullmatch(regex, fq_node_name) is not None


def is_wildcard_pattern(pattern: str) -> bool:
    return "*" in pattern


# ------------------------------------------------------------------ parameter values
# Parameter types by the names rclpy's Parameter.Type uses.
_SCALAR_TYPES = {bool: "BOOL", int: "INTEGER", float: "DOUBLE", str: "STRING"}
_ARRAY_TYPES = {"BOOL": "BOOL_ARRAY", "INTEGER": "INTEGER_ARRAY", "DOUBLE": "DOUBLE_ARRAY",
                "STRING": "STRING_ARRAY"}


def parameter_type_of(value) -> str:
    """ROS parameter type name of a Python value (``"DOUBLE"``, ``"STRING_ARRAY"``, ...)."""
    if value is None:
        return "NOT_SET"
    if isinstance(value, (bytes, bytearray)):
        return "BYTE_ARRAY"
    for py, name in _SCALAR_TYPES.items():
        if type(value) is py:
            return name
    if hasattr(value, "dtype") and hasattr(value, "tolist"):  # numpy scalar/array
        return parameter_type_of(value.tolist())
    if isinstance(value, (list, tuple)):
        if not value:
            return "EMPTY_ARRAY"
        kinds = {parameter_type_of(v) for v in value}
        if len(kinds) == 1 and (kind := kinds.pop()) in _ARRAY_TYPES:
            return _ARRAY_TYPES[kind]
        raise ParameterError(f"parameter value {value!r}: an array must hold one of bool, int, "
                             "float or str, all of the same type")
    raise ParameterError(f"parameter value {value!r} of type {type(value).__name__}: expected "
                         "bool, int, float, str, bytes or a homogeneous list of those")


def coerce_parameter_value(name: str, node: str, value, expected_type: str):
    """Check ``value`` against a declared type; return it in canonical form (lists for arrays).

    The rule is rclpy's static typing: the type must match exactly (an int is not accepted
    for a DOUBLE parameter, write ``2.0``); an empty list is accepted for any array type.
    """
    actual = parameter_type_of(value)
    if actual == "EMPTY_ARRAY" and expected_type.endswith("_ARRAY"):
        return [] if expected_type != "BYTE_ARRAY" else b""
    if actual != expected_type:
        hint = ""
        if expected_type == "DOUBLE" and actual == "INTEGER":
            hint = f" (write {value}.0 for a float)"
        raise ParameterError(f"parameter '{name}' of node '{node}': value {value!r} has type "
                             f"{actual}, expected {expected_type}{hint}")
    if isinstance(value, tuple) or (hasattr(value, "tolist") and not isinstance(value, (bytes, bytearray))):
        value = list(value.tolist() if hasattr(value, "tolist") else value)
    return value


def parse_param_value(text: str):
    """YAML-typed value of ``-p name:=text`` (rcl parses it as a YAML scalar or sequence)."""
    try:
        value = safe_load_yaml_text(text, f"parameter value {text!r}") if text != "" else ""
    except ConfigFileError as exc:
        raise RosArgsError(str(exc)) from None
    if value is None:
        raise RosArgsError(f"parameter value {text!r}: null is not a parameter value")
    if isinstance(value, dict):
        raise RosArgsError(f"parameter value {text!r}: a mapping is not a parameter value")
    parameter_type_of(value)  # validates homogeneity
    return value


def flatten_parameters(tree: dict, prefix: str = "") -> dict:
    """``{"a": {"b": 1}}`` → ``{"a.b": 1}`` (ROS parameter groups)."""
    out = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flatten_parameters(value, name + "."))
        else:
            if value is None:
                raise ParameterError(f"parameter '{name}': null is not a parameter value")
            parameter_type_of(value)
            out[name] = value
    return out


#: Largest parameters file read (the shipped ones are about 6 kB).
PARAMS_FILE_MAX_BYTES = 1024 * 1024


def load_params_file(path) -> list:
    """Entries ``[(node_key, {param: value})]`` of a ROS 2 parameter file, in file order.

    Raises
    ------
    RosArgsError
        One line: missing file, larger than :data:`PARAMS_FILE_MAX_BYTES`, invalid YAML,
        an alias bomb (:func:`fdi_monitor.yamlsafe.safe_load_yaml`), or not the layout
        ``<node>: {ros__parameters: {...}}``.
    """
    path = Path(path)
    try:
        doc = safe_load_yaml(path, "--params-file", max_bytes=PARAMS_FILE_MAX_BYTES)
    except ConfigFileError as exc:
        raise RosArgsError(str(exc)) from None
    if not isinstance(doc, dict):
        raise RosArgsError(f"--params-file {str(path)!r}: expected a mapping "
                           "'<node name>: {ros__parameters: {...}}'")
    entries: list = []

    def walk(node: dict, keys: list):
        for key, value in node.items():
            if key == "ros__parameters":
                if not keys:
                    raise RosArgsError(f"--params-file {str(path)!r}: 'ros__parameters' "
                                       "needs a node name above it")
                if not isinstance(value, dict):
                    raise RosArgsError(f"--params-file {str(path)!r}: 'ros__parameters' of "
                                       f"{'/'.join(keys)!r} must be a mapping")
                node_key = "/".join(k.strip("/") for k in keys)
                entries.append(("/" + node_key, flatten_parameters(value)))
            elif isinstance(value, dict):
                walk(value, keys + [str(key)])
            else:
                raise RosArgsError(f"--params-file {str(path)!r}: key {key!r} under "
                                   f"{'/'.join(keys) or 'the top level'!r} is not a node name "
                                   "(parameters go under 'ros__parameters:')")

    walk(doc, [])
    return entries


# ------------------------------------------------------------------ command line
@dataclass
class Remap:
    node: str | None  # original node name the rule is restricted to, or None
    source: str
    target: str


@dataclass
class RosArgs:
    """Parsed ROS arguments of one process."""

    remaps: list = field(default_factory=list)          # [Remap]
    cli_params: list = field(default_factory=list)      # [(node or None, name, value)]
    param_files: list = field(default_factory=list)     # [(path, [(node_key, {..})])]
    log_levels: dict = field(default_factory=dict)      # {logger name or "": level}
    unparsed: list = field(default_factory=list)        # non-ROS arguments (incl. argv[0])

    # -- node identity
    def node_name_for(self, name: str) -> str:
        for rule in self.remaps:
            if rule.source == "__node" and rule.node in (None, name):
                return validate_node_name(rule.target)
        return name

    def namespace_for(self, name: str, namespace: str) -> str:
        for rule in self.remaps:
            if rule.source == "__ns" and rule.node in (None, name):
                return normalize_namespace(rule.target)
        return namespace

    def topic_remaps_for(self, original_name: str) -> list:
        return [r for r in self.remaps if r.source not in ("__node", "__ns")
                and r.node in (None, original_name)]

    # -- parameters
    def overrides_for(self, original_name: str, fq_name: str) -> dict:
        """``{name: (value, source, specific)}`` for one node, precedence applied."""
        result: dict = {}
        # parameter files: wildcard entries first, then exact ones; later files win
        for specific in (False, True):
            for path, entries in self.param_files:
                for key, params in entries:
                    if is_wildcard_pattern(key) == specific:
                        continue
                    if node_pattern_matches(key, fq_name):
                        for pname, value in params.items():
                            result[pname] = (value, f"--params-file {path} ({key})", specific)
        # command line beats files; node-prefixed beats global
        for specific in (False, True):
            for target, pname, value in self.cli_params:
                if (target is not None) != specific:
                    continue
                names = (original_name, fq_name, fq_name.lstrip("/"), fq_name.rsplit("/", 1)[-1])
                if target is None or target in names:
                    result[pname] = (value, f"-p {'' if target is None else target + ':'}{pname}",
                                     specific)
        return result


def _split_assignment(text: str, option: str):
    if ":=" not in text:
        raise RosArgsError(f"{option} {text!r}: expected 'name:=value'")
    lhs, rhs = text.split(":=", 1)
    node = None
    if ":" in lhs:
        node, lhs = lhs.split(":", 1)
        if not node:
            raise RosArgsError(f"{option} {text!r}: empty node name before ':'")
    if not lhs:
        raise RosArgsError(f"{option} {text!r}: empty name before ':='")
    return node, lhs, rhs


def parse_ros_args(argv) -> RosArgs:
    """Parse a full argv (``sys.argv``-like); everything outside ``--ros-args`` is kept.

    Raises :class:`RosArgsError` naming the bad argument (unknown flag, missing value,
    malformed ``name:=value``, missing params file).
    """
    args = RosArgs()
    argv = list(argv or [])
    i = 0
    in_ros = False
    while i < len(argv):
        arg = argv[i]
        if arg == "--ros-args":
            in_ros = True
            i += 1
            continue
        if not in_ros:
            args.unparsed.append(arg)
            i += 1
            continue
        if arg == "--":
            in_ros = False
            i += 1
            continue

        def value_of(option):
            if i + 1 >= len(argv):
                raise RosArgsError(f"{option}: missing value")
            return argv[i + 1]

        if arg in ("-p", "--param"):
            node, name, text = _split_assignment(value_of(arg), arg)
            args.cli_params.append((node, name, parse_param_value(text)))
            i += 2
        elif arg in ("-r", "--remap"):
            node, source, target = _split_assignment(value_of(arg), arg)
            if not target:
                raise RosArgsError(f"{arg} {argv[i + 1]!r}: empty replacement after ':='")
            if source == "__node":
                validate_node_name(target)
            elif source == "__ns":
                normalize_namespace(target)
            args.remaps.append(Remap(node, source, target))
            i += 2
        elif arg == "--params-file":
            path = value_of(arg)
            args.param_files.append((path, load_params_file(path)))
            i += 2
        elif arg == "--log-level":
            text = value_of(arg)
            if ":=" in text:
                name, level = text.split(":=", 1)
            else:
                name, level = "", text
            args.log_levels[name] = level.lower()
            i += 2
        elif arg in ("-e", "--enclave"):
            value_of(arg)
            i += 2
        elif arg in ("--disable-rosout-logs", "--enable-rosout-logs", "--disable-stdout-logs",
                     "--enable-stdout-logs", "--disable-external-lib-logs",
                     "--enable-external-lib-logs"):
            i += 1
        else:
            raise RosArgsError(f"unknown ROS argument {arg!r} (expected -p, -r, --params-file, "
                               "--log-level, --enclave)")
    return args
