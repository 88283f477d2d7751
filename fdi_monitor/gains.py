"""Observer gains as plain data: the PI multiobserver's ``K_Pi``, ``K_I`` and the descriptor
observers' ``S``, ``L̄_d``, ``L_p^i`` (with the design's ``P`` and ``γ``), each with its YAML file.

They sit below both :mod:`fdi_monitor.synthesis` (which produces them) and
:mod:`fdi_monitor.observers` (which runs them); the observer modules re-export them.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from fdi_monitor.multimodel import DecoupledMultiModel
from fdi_monitor.plaindata import check_header, load_yaml, to_plain, write_yaml

__all__ = ["PIGains", "DescriptorGains", "is_decoupled", "PI_GAINS_FORMAT", "DESCRIPTOR_GAINS_FORMAT"]

PI_GAINS_FORMAT = "fdi_monitor/pi_gains"
PI_GAINS_FORMAT_VERSION = 1
DESCRIPTOR_GAINS_FORMAT = "fdi_monitor/descriptor_gains"
DESCRIPTOR_GAINS_FORMAT_VERSION = 1


# ----------------------------------------------------------------------------------------
# Gains
# ----------------------------------------------------------------------------------------
@dataclass
class PIGains:
    """PI multiobserver gains ``K_Pi`` (n_i × p, one per local model) and ``K_I`` (l × p).

    ``certificate`` is the plain-data form of the synthesis
    :class:`~fdi_monitor.synthesis.certificate.Certificate` (or ``None`` for hand-set gains);
    ``method`` says where the gains come from (``"h2"``, ``"decay"``, ``"published"`` ...).
    """

    K_P: list[np.ndarray]
    K_I: np.ndarray
    method: str = ""
    certificate: dict | None = None
    provenance: dict = field(default_factory=dict)

    def __post_init__(self):
        if not isinstance(self.K_P, (list, tuple)) or not self.K_P:
            raise ValueError("`K_P`: expected a non-empty list of (n_i × p) matrices, one per local model")
        self.K_P = [np.atleast_2d(np.asarray(k, dtype=float)) for k in self.K_P]
        self.K_I = np.atleast_2d(np.asarray(self.K_I, dtype=float))
        p = self.K_I.shape[1]
        for i, k in enumerate(self.K_P):
            if k.ndim != 2 or k.shape[1] != p:
                raise ValueError(f"`K_P[{i}]`: shape {k.shape}, expected (n_{i}, {p}) to match K_I's {p} columns")
        for name, arr in [("K_I", self.K_I)] + [(f"K_P[{i}]", k) for i, k in enumerate(self.K_P)]:
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"`{name}`: contains NaN or Inf")

    def check(self, model: DecoupledMultiModel) -> None:
        """Raise ``ValueError`` naming the gain whose shape does not fit ``model``."""
        p, l = model.n_outputs, model.n_faults
        if len(self.K_P) != model.n_models:
            raise ValueError(f"`K_P`: {len(self.K_P)} matrices for a model with {model.n_models} local models")
        for i, (k, lm) in enumerate(zip(self.K_P, model.models)):
            if k.shape != (lm.n, p):
                raise ValueError(f"`K_P[{i}]`: shape {k.shape}, expected ({lm.n}, {p}) for local model {i}")
        if self.K_I.shape != (l, p):
            raise ValueError(f"`K_I`: shape {self.K_I.shape}, expected ({l}, {p}) (faults × outputs)")

    def to_dict(self) -> dict:
        return {"format": PI_GAINS_FORMAT, "format_version": PI_GAINS_FORMAT_VERSION,
                "method": self.method,
                "K_P": [k.tolist() for k in self.K_P], "K_I": self.K_I.tolist(),
                "certificate": to_plain(self.certificate) if self.certificate is not None else None,
                "provenance": to_plain(self.provenance)}

    def save(self, path: str | Path, header: str = "") -> None:
        write_yaml(path, self.to_dict(), header)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "PIGains":
        check_header(d, "gains file", PI_GAINS_FORMAT, PI_GAINS_FORMAT_VERSION, ("K_P", "K_I"))
        return cls(K_P=list(d["K_P"]), K_I=d["K_I"], method=str(d.get("method") or ""),
                   certificate=d.get("certificate"), provenance=dict(d.get("provenance") or {}))

    @classmethod
    def load(cls, path: str | Path) -> "PIGains":
        return load_yaml(path, cls.from_dict)

    @classmethod
    def diagonal(cls, kp: Sequence[Sequence[float]], ki: Sequence[float], **kw) -> "PIGains":
        """Gains ``K_Pi = diag(kp[i])``, ``K_I = diag(ki)`` (the form of eq. 36)."""
        return cls(K_P=[np.diag(np.asarray(k, dtype=float)) for k in kp],
                   K_I=np.diag(np.asarray(ki, dtype=float)), **kw)


# ----------------------------------------------------------------------------------------
# Structure
# ----------------------------------------------------------------------------------------
def _is_diag(a: np.ndarray) -> bool:
    return a.ndim == 2 and a.shape[0] == a.shape[1] and np.count_nonzero(a - np.diag(np.diag(a))) == 0


def is_decoupled(model: DecoupledMultiModel, gains: PIGains | None = None) -> bool:
    """True when the per-channel decoupling of docs/method.md §4.2 applies: every ``A_i``, ``C_i``,
    ``E_i`` and ``M`` square diagonal of the output dimension (and the gains diagonal)."""
    p = model.n_outputs
    if model.n_faults != p or not _is_diag(model.M):
        return False
    for lm in model.models:
        if lm.n != p or not (_is_diag(lm.A) and _is_diag(lm.C) and _is_diag(lm.E)):
            return False
    if gains is not None:
        if not all(_is_diag(k) for k in gains.K_P) or not _is_diag(gains.K_I):
            return False
    return True


# ----------------------------------------------------------------------------------------
# gains file
# ----------------------------------------------------------------------------------------
@dataclass
class DescriptorGains:
    """Gains of a descriptor observer (docs/method.md §5.5): ``S``, ``L̄_d`` and per-rule ``L_p^i``
    (augmented, ``n̄ × p``: rows ``[L_p; L_i^1; …; L_i^q]``), plus the design's ``P``, ``γ``
    and a summary of how they were obtained (``design``)."""

    structure: str
    q: int
    rho_d: float
    S: np.ndarray
    L_d: np.ndarray
    L_p: list
    P: np.ndarray | None = None
    gamma: float | None = None
    design: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.structure not in ("pmid", "pd"):
            raise ValueError(f"gains `structure` = {self.structure!r}: must be 'pmid' or 'pd'")
        self.S = np.asarray(self.S, dtype=float)
        self.L_d = np.asarray(self.L_d, dtype=float)
        self.L_p = [np.asarray(L, dtype=float) for L in self.L_p]
        if self.P is not None:
            self.P = np.asarray(self.P, dtype=float)
        nb = self.S.shape[0]
        if self.S.shape != (nb, nb):
            raise ValueError(f"gains `S`: shape {self.S.shape} is not square")
        if self.L_d.ndim != 2 or self.L_d.shape[0] != nb:
            raise ValueError(f"gains `L_d`: shape {self.L_d.shape}, expected ({nb}, p)")
        for i, L in enumerate(self.L_p):
            if L.shape != self.L_d.shape:
                raise ValueError(f"gains `L_p[{i}]`: shape {L.shape}, expected {self.L_d.shape}")

    def to_dict(self) -> dict:
        return {"format": DESCRIPTOR_GAINS_FORMAT, "format_version": DESCRIPTOR_GAINS_FORMAT_VERSION,
                "structure": self.structure, "q": int(self.q), "rho_d": float(self.rho_d),
                "gamma": None if self.gamma is None else float(self.gamma),
                "S": self.S.tolist(), "L_d": self.L_d.tolist(),
                "L_p": [L.tolist() for L in self.L_p],
                "P": None if self.P is None else self.P.tolist(),
                "design": to_plain(self.design)}

    def save(self, path: str | Path, header: str = "") -> None:
        write_yaml(path, self.to_dict(), header, width=160)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "DescriptorGains":
        if not isinstance(d, Mapping) or d.get("format") != DESCRIPTOR_GAINS_FORMAT:
            raise ValueError(f"gains file: `format` must be {DESCRIPTOR_GAINS_FORMAT!r}")
        if d.get("format_version") != DESCRIPTOR_GAINS_FORMAT_VERSION:
            raise ValueError(f"gains file: `format_version` = {d.get('format_version')!r}: expected "
                             f"{DESCRIPTOR_GAINS_FORMAT_VERSION}")
        for key in ("structure", "S", "L_d", "L_p"):
            if key not in d:
                raise ValueError(f"gains file: `{key}` is missing")
        return cls(structure=d["structure"], q=int(d.get("q", 1)), rho_d=float(d.get("rho_d", 0.0)),
                   S=d["S"], L_d=d["L_d"], L_p=list(d["L_p"]), P=d.get("P"), gamma=d.get("gamma"),
                   design=dict(d.get("design") or {}))

    @classmethod
    def load(cls, path: str | Path) -> "DescriptorGains":
        return load_yaml(path, cls.from_dict)
