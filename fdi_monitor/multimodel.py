"""Discrete decoupled multi-model with unknown inputs ([DFIM] eqs. 5-7 and 12; docs/method.md §3.4, §4.1).

Local model i (``i = 0..N-1``), all driven by the same input ``u``::

    x_i(k+1) = A_i x_i(k) + B_i u(k) + D_i + E_i f(k)
    y_i(k)   = C_i x_i(k) + M f(k)
    y(k)     = Σ_i V_i(k) y_i(k),      0 ≤ V_i ≤ 1,  Σ_i V_i = 1

Local state dimensions ``n_i`` may differ (heterogeneous multi-model, Orjuela et al. 2009), so
an ARX(2,2) local model and a first-order one can coexist.  ``f ∈ R^l`` is the unknown input
(sensor faults: ``E_i = 0``, ``M = 0.2 I``, eqs. 34-35).

Validities are described by a :class:`GaussianValidity` (Chiu memberships of docs/method.md §3.1,
normalised as in docs/method.md §3.4) or left to the caller (``validity=None``: the observer is given ``V``).

The object is plain data: it saves to and loads from YAML (numbers as nested lists) with its
provenance, and loading checks every dimension, naming what is inconsistent.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from fdi_monitor.plaindata import as_matrix, as_vector, check_header, load_yaml, to_plain, write_yaml

__all__ = ["LocalModel", "GaussianValidity", "DecoupledMultiModel", "ModelFileError"]

FORMAT = "fdi_monitor/decoupled_multimodel"
FORMAT_VERSION = 1


class ModelFileError(ValueError):
    """A model file or model object is malformed; the message names the bad entry."""


def _matrix(value: Any, name: str, shape: tuple[int | None, int | None]) -> np.ndarray:
    return as_matrix(value, name, shape, error=ModelFileError)


def _vector(value: Any, name: str, length: int | None) -> np.ndarray:
    return as_vector(value, name, length, error=ModelFileError)




@dataclass(frozen=True)
class LocalModel:
    """One local model ``(A_i, B_i, C_i, D_i, E_i)``; ``M`` is shared (on the multi-model)."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    E: np.ndarray

    @property
    def n(self) -> int:
        return self.A.shape[0]

    def spectral_radius(self) -> float:
        return float(np.max(np.abs(np.linalg.eigvals(self.A)))) if self.n else 0.0

    def steady_state(self, u: np.ndarray) -> np.ndarray:
        """Equilibrium state for a constant input (``(I − A)⁻¹ (B u + D)``)."""
        u = np.atleast_1d(np.asarray(u, dtype=float))
        return np.linalg.solve(np.eye(self.n) - self.A, self.B @ u + self.D)


@dataclass(frozen=True)
class GaussianValidity:
    """Validities from Chiu cluster memberships (docs/method.md §3.1, §3.4).

    ``z`` is built from named signals (``signals``: entries ``"u0"``, ``"y2"`` ... index the
    input / measured output vectors), min-max normalised with ``z_min``/``z_max``; then
    ``μ_i = exp(−α ‖z − c_i‖²)``, ``α = 4 / radius²`` and ``V_i = μ_i / Σ_l μ_l``.
    """

    centres: np.ndarray          # (N, d) in normalised coordinates
    radius: float                # r_a of docs/method.md §3.1
    z_min: np.ndarray            # (d,)
    z_max: np.ndarray            # (d,)
    signals: tuple[str, ...]     # length d

    def __post_init__(self):
        d = len(self.signals)
        if self.centres.ndim != 2 or self.centres.shape[1] != d:
            raise ModelFileError(f"`validity.centres`: shape {self.centres.shape}, expected (N, {d}) "
                                 f"for signals {list(self.signals)}")
        for name, arr in (("z_min", self.z_min), ("z_max", self.z_max)):
            if arr.shape != (d,):
                raise ModelFileError(f"`validity.{name}`: length {arr.size}, expected {d}")
        if np.any(self.z_max <= self.z_min):
            raise ModelFileError("`validity.z_max` must exceed `validity.z_min` in every coordinate")
        if not (self.radius > 0 and math.isfinite(self.radius)):
            raise ModelFileError(f"`validity.radius` = {self.radius}: must be a positive number")
        for s in self.signals:
            if len(s) < 2 or s[0] not in "uy" or not s[1:].isdigit():
                raise ModelFileError(f"`validity.signals`: entry {s!r} must look like 'u0' or 'y2'")

    @property
    def alpha(self) -> float:
        return 4.0 / self.radius ** 2

    def signal_index(self) -> tuple[np.ndarray, np.ndarray]:
        """(is_output, index) per coordinate of z."""
        is_y = np.array([s[0] == "y" for s in self.signals])
        idx = np.array([int(s[1:]) for s in self.signals])
        return is_y, idx

    def build_z(self, u: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Normalised scheduling vectors; ``u`` (K, m) and ``y`` (K, p) → (K, d)."""
        u = np.atleast_2d(np.asarray(u, dtype=float))
        y = np.atleast_2d(np.asarray(y, dtype=float))
        is_y, idx = self.signal_index()
        raw = np.where(is_y[None, :], y[:, np.minimum(idx, y.shape[1] - 1)],
                       u[:, np.minimum(idx, u.shape[1] - 1)])
        return (raw - self.z_min) / (self.z_max - self.z_min)

    def memberships(self, z: np.ndarray) -> np.ndarray:
        d2 = np.sum((np.atleast_2d(z)[:, None, :] - self.centres[None, :, :]) ** 2, axis=2)
        return np.exp(-self.alpha * d2)

    def validities(self, u: np.ndarray, y: np.ndarray) -> np.ndarray:
        """``V`` of shape (K, N); rows sum to one.  Far from every centre all memberships
        underflow; the nearest centre then takes the whole weight (computed in log space)."""
        z = self.build_z(u, y)
        d2 = np.sum((z[:, None, :] - self.centres[None, :, :]) ** 2, axis=2)
        logits = -self.alpha * d2
        logits -= logits.max(axis=1, keepdims=True)
        w = np.exp(logits)
        return w / w.sum(axis=1, keepdims=True)

    def to_dict(self) -> dict:
        return {"kind": "gaussian_membership", "radius": float(self.radius),
                "signals": list(self.signals), "centres": self.centres.tolist(),
                "z_min": self.z_min.tolist(), "z_max": self.z_max.tolist()}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], n_models: int | None = None) -> "GaussianValidity":
        if d.get("kind") != "gaussian_membership":
            raise ModelFileError(f"`validity.kind` = {d.get('kind')!r}: expected 'gaussian_membership'")
        for key in ("radius", "signals", "centres", "z_min", "z_max"):
            if key not in d:
                raise ModelFileError(f"`validity.{key}` is missing")
        signals = tuple(str(s) for s in d["signals"])
        centres = _matrix(d["centres"], "validity.centres", (n_models, len(signals)))
        return cls(centres=centres, radius=float(d["radius"]),
                   z_min=_vector(d["z_min"], "validity.z_min", len(signals)),
                   z_max=_vector(d["z_max"], "validity.z_max", len(signals)), signals=signals)


@dataclass
class DecoupledMultiModel:
    """N local models sharing input ``u ∈ R^m``, output ``y ∈ R^p`` and fault ``f ∈ R^l``."""

    models: list[LocalModel]
    M: np.ndarray
    sample_time: float
    validity: GaussianValidity | None = None
    output_names: tuple[str, ...] = ()
    output_units: tuple[str, ...] = ()
    input_names: tuple[str, ...] = ()
    provenance: dict = field(default_factory=dict)
    # optional ``envelope`` section: plain data of fdi_monitor.envelope.OperatingEnvelope
    envelope: dict | None = None

    def __post_init__(self):
        self.validate()

    # -- dimensions ---------------------------------------------------------------------
    @property
    def n_models(self) -> int:
        return len(self.models)

    @property
    def n_outputs(self) -> int:
        return self.M.shape[0]

    @property
    def n_faults(self) -> int:
        return self.M.shape[1]

    @property
    def n_inputs(self) -> int:
        return self.models[0].B.shape[1]

    @property
    def state_dims(self) -> list[int]:
        return [m.n for m in self.models]

    def validate(self) -> None:
        """Check every dimension; raise :class:`ModelFileError` naming the inconsistency."""
        if not self.models:
            raise ModelFileError("`models`: at least one local model is required")
        self.M = _matrix(self.M, "M", (None, None))
        p, l = self.M.shape
        B0 = np.asarray(self.models[0].B, dtype=float)
        m = 1 if B0.ndim <= 1 else B0.shape[1]  # a 1-D B means a single input
        checked = []
        for i, lm in enumerate(self.models):
            A = _matrix(lm.A, f"models[{i}].A", (None, None))
            n = A.shape[0]
            if A.shape[1] != n:
                raise ModelFileError(f"`models[{i}].A`: shape {A.shape} is not square")
            B = _matrix(lm.B, f"models[{i}].B", (n, m))
            C = _matrix(lm.C, f"models[{i}].C", (p, n))
            D = _vector(lm.D, f"models[{i}].D", n)
            E = _matrix(lm.E, f"models[{i}].E", (n, l)) if np.size(lm.E) else np.zeros((n, l))
            checked.append(LocalModel(A, B, C, D, E))
        self.models = checked
        if not (self.sample_time > 0 and math.isfinite(self.sample_time)):
            raise ModelFileError(f"`sample_time` = {self.sample_time}: must be a positive number of seconds")
        for name, names, size in (("output_names", self.output_names, p),
                                  ("output_units", self.output_units, p),
                                  ("input_names", self.input_names, m)):
            if names and len(names) != size:
                raise ModelFileError(f"`{name}`: {len(names)} entries, expected {size}")
        self.output_names = tuple(self.output_names) or tuple(f"y{j}" for j in range(p))
        self.output_units = tuple(self.output_units) or ("",) * p
        self.input_names = tuple(self.input_names) or tuple(f"u{j}" for j in range(m))
        if self.validity is not None:
            if self.validity.centres.shape[0] != len(self.models):
                raise ModelFileError(f"`validity.centres`: {self.validity.centres.shape[0]} centres for "
                                     f"{len(self.models)} local models")
            is_y, idx = self.validity.signal_index()
            for s, y_sig, j in zip(self.validity.signals, is_y, idx):
                if j >= (p if y_sig else m):
                    raise ModelFileError(f"`validity.signals`: {s!r} is out of range "
                                         f"({p} outputs, {m} inputs)")

    # -- stacked (augmented) matrices, docs/method.md §4.1 ------------------------------------------
    def stacked(self) -> dict[str, np.ndarray]:
        """``A = diag(A_i)``, ``B``, ``D``, ``E`` stacked, and vertex output matrices
        ``Cv[i] = [0 … C_i … 0]`` (p × n); docs/method.md §4.1."""
        from scipy.linalg import block_diag

        dims = self.state_dims
        offsets = np.concatenate([[0], np.cumsum(dims)])
        n = int(offsets[-1])
        Cv = np.zeros((self.n_models, self.n_outputs, n))
        for i, lm in enumerate(self.models):
            Cv[i][:, offsets[i]:offsets[i + 1]] = lm.C
        return {"A": block_diag(*[lm.A for lm in self.models]),
                "B": np.vstack([lm.B for lm in self.models]),
                "D": np.concatenate([lm.D for lm in self.models]),
                "E": np.vstack([lm.E for lm in self.models]),
                "Cv": Cv, "offsets": offsets}

    def max_spectral_radius(self) -> float:
        return max(lm.spectral_radius() for lm in self.models)

    # -- simulation --------------------------------------------------------------------
    def simulate(self, u: np.ndarray, V: np.ndarray, x0: Sequence[np.ndarray] | None = None,
                 f: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Free-run the multi-model: ``u`` (K, m), ``V`` (K, N) → ``y`` (K, p), states (K, n).

        ``f`` (K, l) optional unknown input.  ``x0`` defaults to each model's steady state for
        ``u[0]``.
        """
        u = np.asarray(u, dtype=float).reshape(len(u), -1)
        K = u.shape[0]
        V = np.asarray(V, dtype=float)
        if V.shape != (K, self.n_models):
            raise ValueError(f"`V`: shape {V.shape}, expected ({K}, {self.n_models})")
        f = np.zeros((K, self.n_faults)) if f is None else np.asarray(f, dtype=float).reshape(K, -1)
        xs = [np.array(x, dtype=float) for x in x0] if x0 is not None else \
            [lm.steady_state(u[0]) for lm in self.models]
        y = np.zeros((K, self.n_outputs))
        states = np.zeros((K, sum(self.state_dims)))
        for k in range(K):
            yk = self.M @ f[k]
            col = 0
            for i, lm in enumerate(self.models):
                yk = yk + V[k, i] * (lm.C @ xs[i])
                states[k, col:col + lm.n] = xs[i]
                col += lm.n
                xs[i] = lm.A @ xs[i] + lm.B @ u[k] + lm.D + lm.E @ f[k]
            y[k] = yk
        return y, states

    # -- YAML ----------------------------------------------------------------------------
    def to_dict(self) -> dict:
        return {
            "format": FORMAT, "format_version": FORMAT_VERSION,
            "sample_time": float(self.sample_time),
            "input_names": list(self.input_names),
            "output_names": list(self.output_names),
            "output_units": list(self.output_units),
            "M": self.M.tolist(),
            "models": [{"A": lm.A.tolist(), "B": lm.B.tolist(), "C": lm.C.tolist(),
                        "D": lm.D.tolist(), "E": lm.E.tolist()} for lm in self.models],
            "validity": self.validity.to_dict() if self.validity is not None else None,
            "provenance": to_plain(self.provenance),
            **({"envelope": to_plain(self.envelope)} if self.envelope is not None else {}),
        }

    def save(self, path: str | Path, header: str = "") -> None:
        write_yaml(path, self.to_dict(), header)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "DecoupledMultiModel":
        check_header(d, "model file", FORMAT, FORMAT_VERSION, ("sample_time", "M", "models"),
                     error=ModelFileError)
        if not isinstance(d["models"], list) or not d["models"]:
            raise ModelFileError("`models`: expected a non-empty list of local models")
        models = []
        for i, md in enumerate(d["models"]):
            if not isinstance(md, Mapping):
                raise ModelFileError(f"`models[{i}]`: expected a mapping with A, B, C, D")
            for key in ("A", "B", "C", "D"):
                if key not in md:
                    raise ModelFileError(f"`models[{i}].{key}` is missing")
            models.append(LocalModel(md["A"], md["B"], md["C"], md["D"], md.get("E", [])))
        validity = d.get("validity")
        try:
            sample_time = float(d["sample_time"])
        except (TypeError, ValueError):
            raise ModelFileError(f"`sample_time` = {d['sample_time']!r}: must be a number") from None
        return cls(models=models, M=d["M"], sample_time=sample_time,
                   validity=GaussianValidity.from_dict(validity, len(models)) if validity else None,
                   output_names=tuple(d.get("output_names") or ()),
                   output_units=tuple(d.get("output_units") or ()),
                   input_names=tuple(d.get("input_names") or ()),
                   provenance=dict(d.get("provenance") or {}),
                   envelope=dict(d["envelope"]) if d.get("envelope") is not None else None)

    @classmethod
    def load(cls, path: str | Path) -> "DecoupledMultiModel":
        return load_yaml(path, cls.from_dict, error=ModelFileError)
