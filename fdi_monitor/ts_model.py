"""Continuous-time Takagi-Sugeno descriptor model ([SAT] eqs. 6-11; docs/method.md §5.2, §5.3).

System (11) of the paper, ``N`` rules sharing ``E, B, C, D, F``::

    E ẋ = Σ_i w_i(z) (A_i x + B u + D d + F f),     y = C x

``E`` (n × n) may be singular (a descriptor / DAE system); ``x ∈ R^n``, ``u ∈ R^m`` (known
input), ``d ∈ R^{n_d}`` (unknown disturbance), ``f ∈ R^k`` (fault), ``y ∈ R^p``.  The rule
weights ``w_i(z) ≥ 0``, ``Σ w_i = 1`` come from membership functions of measured scheduling
variables ``z`` (here: the outputs ``y``, as in the paper where ``z = y = ω``).

Membership objects (plain data, serialisable):

* :class:`BoxMemberships` — product of per-axis triangular memberships on a box
  ``[low, high]`` (docs/method.md §5.2, eqs. 6-7): ``μ_+(z_j) = sat_[0,1]((z_j − low_j)/(high_j − low_j))``,
  ``μ_− = 1 − μ_+``; rule ``i`` ↔ vertex sign vector ``s ∈ {−1, +1}^d`` in
  ``itertools.product((-1, 1), repeat=d)`` order (first axis most significant).  Because the
  weights are multilinear interpolation weights, ``Σ_i w_i v_i = z`` for the vertices ``v_i``
  inside the box, which makes the quasi-LPV construction exact (docs/method.md §5.2).
* :class:`SingleRule` — one rule with weight 1 (a linear descriptor system).

The model saves to and loads from YAML (``format: fdi_monitor/ts_descriptor_model``) and
checks every dimension on construction, naming what is inconsistent.
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np
from numba import njit  # compiled weights: the streaming step calls them once per sample

from fdi_monitor.plaindata import as_matrix, check_header, load_yaml, to_plain, write_yaml


__all__ = ["TSModelError", "BoxMemberships", "SingleRule", "TSDescriptorModel",
           "memberships_from_dict"]

FORMAT = "fdi_monitor/ts_descriptor_model"
FORMAT_VERSION = 1


class TSModelError(ValueError):
    """A T-S model (object or file) is malformed; the message names the bad entry."""


def _matrix(value: Any, name: str, shape: tuple[int | None, int | None]) -> np.ndarray:
    return as_matrix(value, name, shape, error=TSModelError, empty_is_zero=True)


# ----------------------------------------------------------------------------------------
# memberships
# ----------------------------------------------------------------------------------------
@njit(cache=True)
def _box_weights(Z, idx, lo, inv_width, plus, out):
    """Product triangular weights; one code path for one row or many (bit-identical)."""
    K = Z.shape[0]
    d = idx.shape[0]
    N = plus.shape[0]
    mp = np.empty(d)
    for k in range(K):
        for j in range(d):
            v = (Z[k, idx[j]] - lo[j]) * inv_width[j]
            if v < 0.0:
                v = 0.0
            elif v > 1.0:
                v = 1.0
            mp[j] = v
        for i in range(N):
            w = 1.0
            for j in range(d):
                if plus[i, j]:
                    w *= mp[j]
                else:
                    w *= 1.0 - mp[j]
            out[k, i] = w


@dataclass(frozen=True)
class SingleRule:
    """One rule, weight 1 everywhere (a linear descriptor system)."""

    @property
    def n_rules(self) -> int:
        return 1

    def weights(self, z: np.ndarray) -> np.ndarray:
        """``(K, 1)`` array of ones (``z`` is ``(K, ·)`` or one sample)."""
        z = np.asarray(z, dtype=float)
        K = 1 if z.ndim <= 1 else z.shape[0]
        return np.ones((K, 1))

    def check(self, n_outputs: int) -> None:
        return None

    def to_dict(self) -> dict:
        return {"type": "single"}


@dataclass(frozen=True)
class BoxMemberships:
    """Product triangular memberships on the box ``[low, high]`` of the scheduling variables
    ``z = y[indices]`` (docs/method.md §5.2, eqs. 6-7).

    Parameters
    ----------
    low, high : sequence of float
        Box corners per scheduling axis, ``high > low``.
    indices : sequence of int
        Which outputs ``y`` are the scheduling variables (default: all, in order).
    """

    low: tuple[float, ...]
    high: tuple[float, ...]
    indices: tuple[int, ...] = ()

    def __post_init__(self):
        low = tuple(float(v) for v in np.atleast_1d(self.low))
        high = tuple(float(v) for v in np.atleast_1d(self.high))
        if len(low) != len(high) or not low:
            raise TSModelError(f"memberships: `low` ({len(low)} values) and `high` ({len(high)} values) "
                               "must be non-empty and of the same length")
        for j, (a, b) in enumerate(zip(low, high)):
            if not (math.isfinite(a) and math.isfinite(b) and b > a):
                raise TSModelError(f"memberships: axis {j}: need finite low < high, got [{a}, {b}]")
        idx = tuple(int(i) for i in self.indices) if len(self.indices) else tuple(range(len(low)))
        if len(idx) != len(low):
            raise TSModelError(f"memberships: `indices` has {len(idx)} entries for {len(low)} axes")
        object.__setattr__(self, "low", low)
        object.__setattr__(self, "high", high)
        object.__setattr__(self, "indices", idx)
        lo = np.array(low)
        object.__setattr__(self, "_lo", lo)
        object.__setattr__(self, "_inv_width", 1.0 / (np.array(high) - lo))
        signs = np.array(list(itertools.product((-1, 1), repeat=len(low))), dtype=float)
        object.__setattr__(self, "_plus", np.ascontiguousarray(signs > 0))
        object.__setattr__(self, "_idx", np.array(idx, dtype=np.int64))

    @property
    def n_axes(self) -> int:
        return len(self.low)

    @property
    def n_rules(self) -> int:
        return 2 ** self.n_axes

    @property
    def signs(self) -> np.ndarray:
        """``(n_rules, d)`` vertex sign vectors, rule order."""
        return np.where(self._plus, 1.0, -1.0)

    def vertices(self) -> np.ndarray:
        """``(n_rules, d)`` box vertices ``v_i`` (rule order)."""
        return np.where(self._plus, np.array(self.high), np.array(self.low))

    def check(self, n_outputs: int) -> None:
        bad = [i for i in self.indices if not 0 <= i < n_outputs]
        if bad:
            raise TSModelError(f"memberships: `indices` {bad} out of range for {n_outputs} outputs")

    def weights(self, z: np.ndarray) -> np.ndarray:
        """Rule weights ``(K, n_rules)`` for outputs ``z`` of shape ``(K, p)`` or ``(p,)``.

        One compiled kernel for one row or many, so a streaming step and a batch give
        bit-identical weights (the observer's step and batch paths rely on it).
        """
        z = np.asarray(z, dtype=float)
        if z.ndim == 1:
            z = z[None, :]
        if z.ndim != 2 or (z.shape[0] and z.shape[1] <= max(self.indices)):
            raise ValueError(f"memberships: `z` shape {z.shape}: needs columns {list(self.indices)}")
        w = np.empty((z.shape[0], self.n_rules))
        _box_weights(np.ascontiguousarray(z), self._idx, self._lo, self._inv_width, self._plus, w)
        return w

    def inside(self, z: np.ndarray) -> np.ndarray:
        """Boolean per sample: scheduling point inside the (closed) box."""
        z = np.atleast_2d(np.asarray(z, dtype=float))[:, list(self.indices)]
        return np.all((z >= np.array(self.low)) & (z <= np.array(self.high)), axis=1)

    def to_dict(self) -> dict:
        return {"type": "box_triangular", "low": list(self.low), "high": list(self.high),
                "indices": list(self.indices)}


def memberships_from_dict(d: Mapping[str, Any] | None):
    """Build a membership object from its ``to_dict`` form."""
    if d is None:
        return SingleRule()
    if not isinstance(d, Mapping):
        raise TSModelError("`memberships`: expected a mapping with `type`")
    kind = d.get("type")
    if kind == "single":
        return SingleRule()
    if kind == "box_triangular":
        for key in ("low", "high"):
            if key not in d:
                raise TSModelError(f"`memberships.{key}` is missing")
        return BoxMemberships(tuple(d["low"]), tuple(d["high"]), tuple(d.get("indices") or ()))
    raise TSModelError(f"`memberships.type` = {kind!r}: must be 'box_triangular' or 'single'")


# ----------------------------------------------------------------------------------------
# the model
# ----------------------------------------------------------------------------------------
@dataclass
class TSDescriptorModel:
    """T-S descriptor model (11): ``E ẋ = Σ w_i(y)(A_i x + B u + D d + F f)``, ``y = C x``.

    Parameters
    ----------
    E : (n, n) array
        Descriptor matrix, possibly singular.
    A : sequence of (n, n) arrays
        Rule consequent matrices ``A_i``; their number must equal ``memberships.n_rules``.
    B, C, D, F : arrays
        Input (n × m), output (p × n), disturbance (n × n_d; may have 0 columns) and fault
        (n × k) matrices, shared by the rules (as in the paper).
    memberships : BoxMemberships or SingleRule
        Rule weights from the outputs.
    *_names : tuples of str
        Optional channel names (state, input, output, disturbance, fault).
    provenance : dict
        How the model was built (plain data).
    """

    E: np.ndarray
    A: list
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    F: np.ndarray
    memberships: Any = field(default_factory=SingleRule)
    state_names: tuple = ()
    input_names: tuple = ()
    output_names: tuple = ()
    disturbance_names: tuple = ()
    fault_names: tuple = ()
    provenance: dict = field(default_factory=dict)

    def __post_init__(self):
        self.validate()

    # dimensions ------------------------------------------------------------------------
    @property
    def n(self) -> int:
        return self.E.shape[0]

    @property
    def n_rules(self) -> int:
        return len(self.A)

    @property
    def n_inputs(self) -> int:
        return self.B.shape[1]

    @property
    def n_outputs(self) -> int:
        return self.C.shape[0]

    @property
    def n_disturbances(self) -> int:
        return self.D.shape[1]

    @property
    def n_faults(self) -> int:
        return self.F.shape[1]

    @property
    def is_descriptor(self) -> bool:
        """True when ``E`` is singular (a genuine DAE)."""
        return np.linalg.matrix_rank(self.E) < self.n

    def validate(self) -> None:
        """Check every dimension; raise :class:`TSModelError` naming the inconsistency."""
        self.E = _matrix(self.E, "E", (None, None))
        n = self.E.shape[0]
        if self.E.shape != (n, n):
            raise TSModelError(f"`E`: shape {self.E.shape} is not square")
        if isinstance(self.A, np.ndarray) and self.A.ndim == 2:
            self.A = [self.A]
        if not len(self.A):
            raise TSModelError("`A`: at least one rule matrix is required")
        self.A = [_matrix(a, f"A[{i}]", (n, n)) for i, a in enumerate(self.A)]
        self.B = _matrix(self.B, "B", (n, None))
        self.C = _matrix(self.C, "C", (None, n))
        D = np.asarray(self.D, dtype=float)
        self.D = np.zeros((n, 0)) if D.size == 0 else _matrix(D, "D", (n, None))
        self.F = _matrix(self.F, "F", (n, None))
        if self.memberships is None:
            self.memberships = SingleRule()
        if self.memberships.n_rules != len(self.A):
            raise TSModelError(f"`A`: {len(self.A)} rule matrices, but the memberships define "
                               f"{self.memberships.n_rules} rules")
        self.memberships.check(self.n_outputs)
        for name, size, prefix in (("state_names", n, "x"), ("input_names", self.n_inputs, "u"),
                                   ("output_names", self.n_outputs, "y"),
                                   ("disturbance_names", self.n_disturbances, "d"),
                                   ("fault_names", self.n_faults, "f")):
            names = tuple(getattr(self, name) or ())
            if names and len(names) != size:
                raise TSModelError(f"`{name}`: {len(names)} entries, expected {size}")
            setattr(self, name, names or tuple(f"{prefix}{j}" for j in range(size)))

    # evaluation ------------------------------------------------------------------------
    def weights(self, y: np.ndarray) -> np.ndarray:
        """Rule weights ``(K, N)`` from outputs ``y`` (``(K, p)`` or ``(p,)``)."""
        return self.memberships.weights(y)

    def blended_A(self, y: np.ndarray) -> np.ndarray:
        """``Σ_i w_i(y) A_i`` for one output sample ``y``."""
        w = self.weights(y)[0]
        return np.tensordot(w, np.asarray(self.A), axes=1)

    def rhs(self, x, u, y=None, d=None, f=None) -> np.ndarray:
        """Right-hand side ``Σ w_i (A_i x + B u + D d + F f)`` (= ``E ẋ``) for one sample;
        ``y`` (scheduling) defaults to ``C x``."""
        x = np.asarray(x, dtype=float)
        y = self.C @ x if y is None else y
        out = self.blended_A(y) @ x + self.B @ np.asarray(u, dtype=float).reshape(-1)
        if d is not None and self.n_disturbances:
            out = out + self.D @ np.asarray(d, dtype=float).reshape(-1)
        if f is not None:
            out = out + self.F @ np.asarray(f, dtype=float).reshape(-1)
        return out

    # YAML ------------------------------------------------------------------------------
    def to_dict(self) -> dict:
        return {
            "format": FORMAT, "format_version": FORMAT_VERSION,
            "state_names": list(self.state_names), "input_names": list(self.input_names),
            "output_names": list(self.output_names),
            "disturbance_names": list(self.disturbance_names),
            "fault_names": list(self.fault_names),
            "E": self.E.tolist(), "A": [a.tolist() for a in self.A], "B": self.B.tolist(),
            "C": self.C.tolist(), "D": self.D.tolist(), "F": self.F.tolist(),
            "memberships": self.memberships.to_dict(),
            "provenance": to_plain(self.provenance),
        }

    def save(self, path: str | Path, header: str = "") -> None:
        """Write the model as YAML (numbers as nested lists); ``header`` becomes comments."""
        write_yaml(path, self.to_dict(), header)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "TSDescriptorModel":
        check_header(d, "T-S model", FORMAT, FORMAT_VERSION, ("E", "A", "B", "C", "F"),
                     error=TSModelError)
        if not isinstance(d["A"], list) or not d["A"]:
            raise TSModelError("`A`: expected a non-empty list of rule matrices")
        return cls(E=d["E"], A=list(d["A"]), B=d["B"], C=d["C"], D=d.get("D") or [], F=d["F"],
                   memberships=memberships_from_dict(d.get("memberships")),
                   state_names=tuple(d.get("state_names") or ()),
                   input_names=tuple(d.get("input_names") or ()),
                   output_names=tuple(d.get("output_names") or ()),
                   disturbance_names=tuple(d.get("disturbance_names") or ()),
                   fault_names=tuple(d.get("fault_names") or ()),
                   provenance=dict(d.get("provenance") or {}))

    @classmethod
    def load(cls, path: str | Path) -> "TSDescriptorModel":
        return load_yaml(path, cls.from_dict, error=TSModelError)
