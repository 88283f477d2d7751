"""What a gain design proves: solver outcome plus margins recomputed independently.

The solver's word is not trusted: every synthesis routine rebuilds each vertex LMI from the
*returned* gains and Lyapunov matrix with numpy and stores the largest eigenvalue
(negative means the strict LMI holds).  docs/method.md §4.2, §5.6.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from fdi_monitor.plaindata import to_plain

__all__ = ["Certificate", "SynthesisError", "lmi_max_eig"]


class SynthesisError(ValueError):
    """A design request that cannot be met (infeasible, bad argument); the message says why
    and, where known, the bound that was violated."""


def lmi_max_eig(matrix: np.ndarray) -> float:
    """Largest eigenvalue of the symmetric part of ``matrix`` (≺ 0 ⇔ result < 0)."""
    sym = 0.5 * (np.asarray(matrix, dtype=float) + np.asarray(matrix, dtype=float).T)
    return float(np.linalg.eigvalsh(sym)[-1])


@dataclass
class Certificate:
    """Outcome of one synthesis.

    Attributes
    ----------
    method : str
        e.g. ``"pi_decay"``, ``"pi_h2"``, ``"descriptor_hinf_disk"``.
    solver, status : str
        cvxpy solver name and its status string.
    feasible : bool
        True only if the solver reported success *and* every recomputed vertex LMI
        eigenvalue is below ``-tolerance``.
    vertex_max_eig : list of float
        Largest eigenvalue of each vertex LMI, recomputed with numpy from the returned gains.
    alpha, gamma : float or None
        Decay rate reached (docs/method.md §4.2) or attenuation level reached (§5.6).
    extra : dict
        Method-specific figures (bounds, objective, per-channel details, closed-loop poles).
    """

    method: str
    solver: str
    status: str
    feasible: bool
    vertex_max_eig: list[float] = field(default_factory=list)
    alpha: float | None = None
    gamma: float | None = None
    objective: float | None = None
    tolerance: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def margin(self) -> float:
        """``-max(vertex_max_eig)``: how far inside the LMI the returned design is."""
        return -max(self.vertex_max_eig) if self.vertex_max_eig else float("nan")

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["margin"] = self.margin
        return to_plain(d)
