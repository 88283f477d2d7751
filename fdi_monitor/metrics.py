"""Evaluation metrics (docs/method.md §3.5 for NRMSE; detection metrics are added by the evaluation layer).

Pure numpy: no ROS, no files.
"""
from __future__ import annotations

import numpy as np

__all__ = ["nrmse"]


def nrmse(y: np.ndarray, y_hat: np.ndarray, axis: int = 0) -> np.ndarray:
    """``sqrt(Σ (y − ŷ)² / Σ y²)`` per column (docs/method.md §3.5, the Tunisian multi-model papers' form).

    Raises ``ValueError`` on shape mismatch or an all-zero reference.
    """
    y = np.asarray(y, dtype=float)
    y_hat = np.asarray(y_hat, dtype=float)
    if y.shape != y_hat.shape:
        raise ValueError(f"nrmse: `y` shape {y.shape} != `y_hat` shape {y_hat.shape}")
    den = np.sum(y ** 2, axis=axis)
    if np.any(den == 0):
        raise ValueError("nrmse: reference `y` is identically zero in some column")
    return np.sqrt(np.sum((y - y_hat) ** 2, axis=axis) / den)


# -- detection metrics (used by the evaluation layer) -----------------------------------------
__all__ += ["fault_windows", "detection_delay", "false_alarms", "missed_detections",
            "isolation_accuracy", "fault_estimate_nrmse", "alarm_episodes"]


def _as_bool_2d(x: np.ndarray, name: str) -> np.ndarray:
    x = np.asarray(x, dtype=bool)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2:
        raise ValueError(f"`{name}`: shape {x.shape}, expected (K,) or (K, channels)")
    return x


def fault_windows(active: np.ndarray, t: np.ndarray) -> list[tuple[float, float]]:
    """``[(onset, end), …]`` of the runs where the boolean ``active`` (K,) is true."""
    a = np.asarray(active, dtype=bool).reshape(-1)
    t = np.asarray(t, dtype=float).reshape(-1)
    if a.size != t.size:
        raise ValueError(f"`active` has {a.size} samples, `t` has {t.size}")
    edges = np.diff(np.concatenate([[0], a.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    return [(float(t[s]), float(t[e])) for s, e in zip(starts, ends)]


def alarm_episodes(detected: np.ndarray) -> np.ndarray:
    """Number of rising edges (alarm episodes) per channel of ``detected`` (K,) or (K, c)."""
    D = _as_bool_2d(detected, "detected").astype(np.int8)
    rises = np.diff(np.vstack([np.zeros((1, D.shape[1]), dtype=np.int8), D]), axis=0) == 1
    return rises.sum(axis=0)


def detection_delay(t: np.ndarray, detected: np.ndarray, onset: float, end: float = np.inf,
                    grace: float = 0.0) -> float:
    """Time from ``onset`` to the first sample in ``[onset, end + grace]`` where ``detected``
    (K,) is true; ``nan`` if there is none (a missed detection)."""
    t = np.asarray(t, dtype=float).reshape(-1)
    d = np.asarray(detected, dtype=bool).reshape(-1)
    if t.size != d.size:
        raise ValueError(f"`detected` has {d.size} samples, `t` has {t.size}")
    if not np.isfinite(onset):
        raise ValueError(f"`onset` = {onset!r}: expected a finite time")
    idx = np.flatnonzero(d & (t >= onset) & (t <= end + grace))
    return float(t[idx[0]] - onset) if idx.size else float("nan")


def false_alarms(t: np.ndarray, detected: np.ndarray, active: np.ndarray | None = None,
                 grace: float = 0.0) -> dict[str, np.ndarray]:
    """False alarms of each channel of ``detected`` (K, c).

    A sample is *eligible* for a false alarm of channel j when no fault that should fire it
    is active, nor was within the last ``grace`` seconds (``active`` (K, c) says which
    channel's fault is active; None = the record is fault-free).  Returns per channel:
    ``episodes`` (rising edges inside eligible time), ``samples`` (flagged eligible
    samples), ``rate`` (flagged / eligible samples), ``per_hour`` (episodes per hour of
    eligible time).
    """
    t = np.asarray(t, dtype=float).reshape(-1)
    D = _as_bool_2d(detected, "detected")
    if D.shape[0] != t.size:
        raise ValueError(f"`detected` has {D.shape[0]} samples, `t` has {t.size}")
    A = np.zeros_like(D) if active is None else _as_bool_2d(active, "active")
    if A.shape != D.shape:
        raise ValueError(f"`active`: shape {A.shape}, expected {D.shape}")
    eligible = ~A
    if grace > 0:
        dt = float(np.median(np.diff(t))) if t.size > 1 else 1.0
        n = int(round(grace / dt))
        for j in range(A.shape[1]):
            ends = np.flatnonzero(np.diff(A[:, j].astype(np.int8)) == -1)
            for e in ends:
                eligible[e + 1:e + 1 + n, j] = False
    dt = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    flagged = D & eligible
    prev = np.vstack([np.zeros((1, D.shape[1]), dtype=bool), flagged[:-1]])
    episodes = (flagged & ~prev).sum(axis=0)
    n_elig = eligible.sum(axis=0)
    hours = n_elig * dt / 3600.0
    with np.errstate(divide="ignore", invalid="ignore"):
        rate = np.where(n_elig > 0, flagged.sum(axis=0) / np.maximum(n_elig, 1), 0.0)
        per_hour = np.where(hours > 0, episodes / np.where(hours > 0, hours, 1.0), 0.0)
    return {"episodes": episodes, "samples": flagged.sum(axis=0), "rate": rate, "per_hour": per_hour}


def missed_detections(t: np.ndarray, detected: np.ndarray, active: np.ndarray,
                      grace: float = 0.0) -> np.ndarray:
    """Per channel: the number of fault windows of ``active`` (K, c) during which (up to
    ``grace`` s after the end) the channel was never detected."""
    t = np.asarray(t, dtype=float).reshape(-1)
    D = _as_bool_2d(detected, "detected")
    A = _as_bool_2d(active, "active")
    if A.shape != D.shape:
        raise ValueError(f"`active`: shape {A.shape}, expected {D.shape}")
    out = np.zeros(D.shape[1], dtype=int)
    for j in range(D.shape[1]):
        for onset, end in fault_windows(A[:, j], t):
            if np.isnan(detection_delay(t, D[:, j], onset, end, grace)):
                out[j] += 1
    return out


def isolation_accuracy(isolated: np.ndarray, active: np.ndarray,
                       mask: np.ndarray | None = None) -> dict[str, float]:
    """Agreement of the isolated set with the true fault set.

    ``isolated`` and ``active`` are (K, l) booleans.  Over the samples where any fault is
    isolated (and ``mask`` is true, if given): ``exact`` = fraction whose isolated set equals
    the active set, ``correct`` = fraction whose isolated set is a non-empty subset of the
    active set (no wrong fault named), ``wrong`` = fraction naming a fault that is not active.
    """
    I = _as_bool_2d(isolated, "isolated")
    A = _as_bool_2d(active, "active")
    if I.shape != A.shape:
        raise ValueError(f"`isolated`: shape {I.shape}, `active` {A.shape}")
    sel = I.any(axis=1)
    if mask is not None:
        sel &= np.asarray(mask, dtype=bool).reshape(-1)
    n = int(sel.sum())
    if n == 0:
        return {"samples": 0, "exact": float("nan"), "correct": float("nan"), "wrong": float("nan")}
    Ii, Ai = I[sel], A[sel]
    wrong = (Ii & ~Ai).any(axis=1)
    return {"samples": n, "exact": float(np.mean((Ii == Ai).all(axis=1))),
            "correct": float(np.mean(~wrong)), "wrong": float(np.mean(wrong))}


def fault_estimate_nrmse(f: np.ndarray, f_hat: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """``sqrt(Σ (f − f̂)² / Σ f²)`` per channel over ``mask`` (docs/method.md §4's relative RMSE,
    RMSE / RMS(f)); ``nan`` for a channel whose true fault is zero on the mask."""
    f = np.asarray(f, dtype=float)
    f_hat = np.asarray(f_hat, dtype=float)
    if f.shape != f_hat.shape:
        raise ValueError(f"`f` shape {f.shape} != `f_hat` shape {f_hat.shape}")
    if f.ndim == 1:
        f, f_hat = f[:, None], f_hat[:, None]
    if mask is not None:
        m = np.asarray(mask, dtype=bool).reshape(-1)
        f, f_hat = f[m], f_hat[m]
    den = np.sum(f ** 2, axis=0)
    num = np.sum((f - f_hat) ** 2, axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(den > 0, np.sqrt(num / np.where(den > 0, den, 1.0)), np.nan)
