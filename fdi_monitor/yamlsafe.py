"""Bounded YAML loading for configuration files (parameters, monitor, model, gains).

``yaml.safe_load`` refuses arbitrary Python objects but not size: a file of hundreds of
megabytes is read and parsed in full, and a "billion laughs" document (anchors whose
aliases nest, each level repeating the one below) turns a few hundred bytes into a tree
of 10⁹ nodes once anything walks it.  :func:`safe_load_yaml` bounds all three before
anything is built:

* the file size (checked with ``stat`` before reading, so a huge file fails at once);
* the number of aliases (``*name`` references);
* the *expanded* size: the number of nodes the document has when every alias is
  replaced by what it refers to, computed on the composed node graph in linear time
  (``size(n) = 1 + Σ size(child)``, memoised per node); a recursive alias is rejected.

Each failure is one :class:`ConfigFileError` whose message names the file, what it was
for and the limit, ready to be printed as one line.
"""
from __future__ import annotations

from pathlib import Path

import yaml

__all__ = ["ConfigFileError", "safe_load_yaml", "safe_load_yaml_text", "DEFAULT_MAX_BYTES",
           "DEFAULT_MAX_ALIASES", "DEFAULT_MAX_NODES"]

#: Largest configuration file read (the shipped ones are below 20 kB).
DEFAULT_MAX_BYTES = 16 * 1024 * 1024
#: Most aliases a document may use.
DEFAULT_MAX_ALIASES = 100
#: Most nodes a document may have with its aliases expanded.
DEFAULT_MAX_NODES = 1_000_000

_Loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


class ConfigFileError(ValueError):
    """A configuration file (or text) that is missing, too large or not valid bounded YAML."""


def _check_expansion(root, where: str, max_aliases: int, max_nodes: int) -> None:
    sizes: dict = {}
    aliases = 0
    # iterative post-order walk: deep documents must not hit Python's recursion limit
    stack = [(root, False)]
    active: set = set()
    while stack:
        node, done = stack.pop()
        key = id(node)
        if done:
            active.discard(key)
            children = _children(node)
            total = 1 + sum(sizes[id(c)] for c in children)
            if total > max_nodes:
                raise ConfigFileError(f"{where}: more than {max_nodes} YAML nodes once aliases "
                                      "are expanded (an alias bomb?)")
            sizes[key] = total
            continue
        if key in sizes:
            aliases += 1
            if aliases > max_aliases:
                raise ConfigFileError(f"{where}: more than {max_aliases} YAML aliases")
            continue
        if key in active:
            raise ConfigFileError(f"{where}: a recursive YAML alias")
        active.add(key)
        stack.append((node, True))
        for child in _children(node):
            if id(child) in active:
                raise ConfigFileError(f"{where}: a recursive YAML alias")
            stack.append((child, False))


def _children(node) -> list:
    if isinstance(node, yaml.SequenceNode):
        return list(node.value)
    if isinstance(node, yaml.MappingNode):
        return [item for pair in node.value for item in pair]
    return []


def safe_load_yaml_text(text: str, where: str, *, max_aliases: int = DEFAULT_MAX_ALIASES,
                        max_nodes: int = DEFAULT_MAX_NODES):
    """The Python value of one YAML document given as text, with bounded aliases.

    Parameters
    ----------
    text : str
        The document.
    where : str
        What the text is, for messages (``"--params-file 'x.yaml'"``).
    max_aliases, max_nodes : int
        See :data:`DEFAULT_MAX_ALIASES`, :data:`DEFAULT_MAX_NODES`.

    Returns
    -------
    object
        As ``yaml.safe_load`` (None for an empty document).

    Raises
    ------
    ConfigFileError
        Invalid YAML, too many aliases, too many expanded nodes, or a recursive alias.

    Examples
    --------
    >>> safe_load_yaml_text("a: &x [1, 2]\\nb: *x", "example")
    {'a': [1, 2], 'b': [1, 2]}
    """
    loader = _Loader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        _check_expansion(node, where, max_aliases, max_nodes)
        return loader.construct_document(node)
    except yaml.YAMLError as exc:
        first = " ".join(str(exc).split())
        raise ConfigFileError(f"{where}: not valid YAML ({first})") from None
    finally:
        loader.dispose()


def safe_load_yaml(path, what: str, *, max_bytes: int = DEFAULT_MAX_BYTES,
                   max_aliases: int = DEFAULT_MAX_ALIASES, max_nodes: int = DEFAULT_MAX_NODES):
    """The Python value of a YAML configuration file, read within bounds.

    Parameters
    ----------
    path : str or os.PathLike
        The file.
    what : str
        What the file is for, for messages (``"--params-file"``, ``"monitor file"``).
    max_bytes : int
        Largest file size accepted, checked before reading.
    max_aliases, max_nodes : int
        See :func:`safe_load_yaml_text`.

    Returns
    -------
    object
        As ``yaml.safe_load``.

    Raises
    ------
    ConfigFileError
        Missing or unreadable file, larger than ``max_bytes``, not UTF-8, or any failure of
        :func:`safe_load_yaml_text`; the message is one line naming ``what`` and the path.
    """
    path = Path(path)
    where = f"{what} {str(path)!r}"
    if isinstance(max_bytes, bool) or not isinstance(max_bytes, int) or max_bytes <= 0:
        raise ValueError(f"safe_load_yaml: max_bytes={max_bytes!r}, expected an int > 0")
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        raise ConfigFileError(f"{where}: no such file, cannot read it") from None
    except OSError as exc:
        raise ConfigFileError(f"{where}: cannot read ({exc.strerror})") from None
    if not path.is_file():
        raise ConfigFileError(f"{where}: not a regular file")
    if size > max_bytes:
        raise ConfigFileError(f"{where}: {size} bytes, larger than the limit of {max_bytes} bytes")
    try:
        with path.open("rb") as stream:
            data = stream.read(max_bytes + 1)   # the file may have grown since stat
    except OSError as exc:
        raise ConfigFileError(f"{where}: cannot read ({exc.strerror})") from None
    if len(data) > max_bytes:
        raise ConfigFileError(f"{where}: larger than the limit of {max_bytes} bytes")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigFileError(f"{where}: not UTF-8 text (byte {exc.start})") from None
    return safe_load_yaml_text(text, where, max_aliases=max_aliases, max_nodes=max_nodes)
