"""Per-channel parameters of the evaluation stages' constructors (one parser, one message)."""
from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["per_channel"]


def per_channel(value: Any, p: int, name: str, low: float = 0.0, strict: bool = False,
                 allow_inf: bool = False) -> np.ndarray:
    """``value`` (one number, or one per channel) as ``p`` floats, each ``≥ low`` (``> low`` if
    ``strict``) and finite (``+inf`` allowed if ``allow_inf``); ValueError naming ``name``."""
    try:
        v = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"`{name}` = {value!r}: expected a number or one per channel") from None
    if v.size == 1:
        v = np.full(p, float(v[0]))
    if v.size != p:
        raise ValueError(f"`{name}`: {v.size} values, expected 1 or {p} (one per channel)")
    finite = np.isfinite(v) | (allow_inf & np.isposinf(v))
    bad = ~finite | ((v <= low) if strict else (v < low))
    if np.any(bad):
        raise ValueError(f"`{name}` = {v.tolist()}: must be {'> ' if strict else '≥ '}{low:g}"
                         f"{' (or .inf)' if allow_inf else ' and finite'}")
    return v
