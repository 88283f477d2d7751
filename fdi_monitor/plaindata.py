"""Plain-data helpers shared by the model, gains and certificate objects.

Model objects (multi-models, T-S models, gains, monitor files) are plain data saved as YAML
with numbers as nested lists. This module holds what they all need: array checks whose errors
name the bad entry, conversion of numpy values to YAML-safe Python, and YAML writing with a
comment header.
"""
from __future__ import annotations

import math

from pathlib import Path
from typing import Any, Callable, Mapping, TypeVar

import numpy as np
import yaml

__all__ = ["as_matrix", "as_vector", "check_header", "load_yaml", "to_plain", "write_yaml"]

T = TypeVar("T")


def as_matrix(value: Any, name: str, shape: tuple[int | None, int | None], *,
              error: type[Exception] = ValueError, empty_is_zero: bool = False) -> np.ndarray:
    """``value`` as a finite 2-D float array of ``shape`` (``None`` = any size on that axis).

    A 1-D value is read as a column when the expected width is 1. With ``empty_is_zero`` an
    empty value of a fully known shape gives a zero matrix. Errors are ``error`` instances
    whose message starts with the entry name.
    """
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise error(f"`{name}`: not a numeric matrix") from None
    if empty_is_zero and arr.size == 0 and None not in shape:
        return np.zeros(shape)
    if arr.ndim == 1 and shape[1] == 1:
        arr = arr.reshape(-1, 1)
    if arr.ndim == 0 and shape == (1, 1):
        arr = arr.reshape(1, 1)
    if arr.ndim != 2:
        raise error(f"`{name}`: expected a 2-D matrix, got {arr.ndim}-D with shape {arr.shape}")
    for axis, want in enumerate(shape):
        if want is not None and arr.shape[axis] != want:
            raise error(f"`{name}`: shape {arr.shape}, expected "
                        f"({shape[0] if shape[0] is not None else '*'}, "
                        f"{shape[1] if shape[1] is not None else '*'})")
    if not np.all(np.isfinite(arr)):
        raise error(f"`{name}`: contains NaN or Inf")
    return arr


def as_vector(value: Any, name: str, length: int | None, *,
              error: type[Exception] = ValueError) -> np.ndarray:
    """``value`` flattened to a finite 1-D float array of ``length`` (``None`` = any)."""
    try:
        arr = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise error(f"`{name}`: not a numeric vector") from None
    if length is not None and arr.size != length:
        raise error(f"`{name}`: length {arr.size}, expected {length}")
    if not np.all(np.isfinite(arr)):
        raise error(f"`{name}`: contains NaN or Inf")
    return arr


def check_number_fields(obj: Any, positive: tuple[str, ...] = (), nonnegative: tuple[str, ...] = (),
                        positive_int: tuple[str, ...] = (), divides: tuple[str, str] | None = None) -> None:
    """Validate the numeric fields of a parameter dataclass, naming the bad one.

    Every dataclass field must be a finite number (not a bool); ``positive`` ones > 0,
    ``nonnegative`` ones >= 0, ``positive_int`` ones whole numbers >= 1; with
    ``divides = (step, period)``, ``step`` must divide ``period`` into a whole number of steps.

    Raises
    ------
    ValueError
        ``"<Class>.<field> = <value>: <what was expected>"``.
    """
    from dataclasses import fields

    cls = type(obj).__name__
    for f in fields(obj):
        v = getattr(obj, f.name)
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
            raise ValueError(f"{cls}.{f.name} = {v!r}: must be a finite number")
    for names, ok, what in ((positive, lambda v: v > 0, "must be > 0"),
                            (nonnegative, lambda v: v >= 0, "must be >= 0"),
                            (positive_int, lambda v: int(v) == v and v >= 1, "must be a positive integer")):
        for name in names:
            if not ok(getattr(obj, name)):
                raise ValueError(f"{cls}.{name} = {getattr(obj, name)}: {what}")
    if divides is not None:
        step, period = divides
        n = getattr(obj, period) / getattr(obj, step)
        if abs(n - round(n)) > 1e-9 * n or round(n) < 1:
            raise ValueError(f"{cls}.{step} = {getattr(obj, step)}: must divide {period} = "
                             f"{getattr(obj, period)} into a whole number of integration steps")


def to_plain(obj: Any) -> Any:
    """Recursively turn numpy arrays/scalars (and complex numbers, as ``[re, im]``) into
    plain Python so that ``yaml.safe_dump`` and ``json`` accept the result."""
    if isinstance(obj, Mapping):
        return {str(k): to_plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_plain(obj.tolist()) if np.iscomplexobj(obj) else obj.tolist()
    if isinstance(obj, np.generic):
        return to_plain(obj.item())
    if isinstance(obj, complex):
        return [obj.real, obj.imag]
    return obj


def json_safe(obj: Any) -> Any:
    """:func:`to_plain`, with every non-finite float (NaN, ±inf) turned into ``None``:
    standard JSON has no NaN or Infinity, and a missing value reads as ``null``."""
    plain = to_plain(obj)
    if isinstance(plain, Mapping):
        return {k: json_safe(v) for k, v in plain.items()}
    if isinstance(plain, list):
        return [json_safe(v) for v in plain]
    if isinstance(plain, float) and not math.isfinite(plain):
        return None
    return plain


def write_yaml(path: str | Path, data: Mapping[str, Any], header: str = "", *,
               width: int = 120) -> None:
    """Write ``data`` as block YAML with flow-style innermost lists (matrices stay readable);
    each line of ``header`` becomes a ``#`` comment at the top."""
    text = yaml.safe_dump(to_plain(data), sort_keys=False, default_flow_style=None, width=width)
    comment = "".join(f"# {line}\n" for line in header.splitlines()) if header else ""
    Path(path).write_text(comment + text)


def check_header(d: Any, what: str, fmt: str, version: int, required: tuple[str, ...], *,
                 error: type[Exception] = ValueError) -> None:
    """Check the top of a loaded file: a mapping with ``format`` = ``fmt``, ``format_version``
    = ``version`` and every key of ``required``; ``what`` names the kind of file in errors."""
    if not isinstance(d, Mapping):
        raise error(f"{what}: top level must be a mapping")
    if d.get("format") != fmt:
        raise error(f"`format` = {d.get('format')!r}: expected {fmt!r}")
    if d.get("format_version") != version:
        raise error(f"`format_version` = {d.get('format_version')!r}: this version reads {version}")
    for key in required:
        if key not in d:
            raise error(f"`{key}` is missing")


def load_yaml(path: str | Path, build: Callable[[Any], T], *,
              error: type[Exception] = ValueError) -> T:
    """Parse the YAML file at ``path`` within the bounds of
    :func:`fdi_monitor.yamlsafe.safe_load_yaml` (size, aliases, expanded nodes) and return
    ``build(data)``; invalid or unbounded YAML and ``error`` raised by ``build`` come back as
    ``error`` prefixed with the path; a missing file raises ``FileNotFoundError``."""
    from fdi_monitor.yamlsafe import ConfigFileError, safe_load_yaml

    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(2, "No such file or directory", str(path))
    try:
        data = safe_load_yaml(path, "file")
    except ConfigFileError as exc:
        raise error(str(exc)) from None
    try:
        return build(data)
    except error as exc:
        raise error(f"{path}: {exc}") from None
