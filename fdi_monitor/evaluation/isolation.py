"""Fault isolation by a fault-signature (structure) matrix (paper [DFIM] Table 3).

``signature[j][i] = 1`` when fault ``i`` affects residual (evaluated channel) ``j``.  A
detection pattern ``d ∈ {0,1}^p`` is mapped to fault indices:

* ``weak`` (single-fault signature match): the faults whose column equals ``d`` exactly.
  With ``nearest=True`` and no exact match, the column(s) at the smallest Hamming distance
  become *candidates*; a unique nearest column is also isolated.
* ``strong`` (simultaneous faults): the smallest sets of faults whose columns' union equals
  ``d`` exactly (minimal exact covers, parsimony principle).  Faults present in *every*
  minimal cover are isolated; faults in some but not all of them are candidates
  (ambiguous).  For a diagonal signature (Table 3) this is simply "the detected channels".

Both are precomputed into lookup tables indexed by the bit pattern ``Σ_j d_j 2^j``, so a
streaming step and a batch call give identical answers.  ``unexplained`` marks patterns that
no fault combination reproduces (e.g. a residual no fault affects fired).
"""
from __future__ import annotations

from itertools import combinations
from typing import Any, Mapping, Sequence

import numpy as np

__all__ = ["SignatureIsolator", "DIAGONAL"]

DIAGONAL = "diagonal"
_MAX_RESIDUALS = 16
_MAX_FAULTS = 16


class SignatureIsolator:
    """Lookup-table isolation from a binary signature matrix (p residuals × l faults)."""

    def __init__(self, signature: Sequence[Sequence[int]] | np.ndarray, mode: str = "strong",
                 nearest: bool = False, fault_names: Sequence[str] | None = None):
        S = np.array(signature, dtype=float)
        if S.ndim != 2 or S.size == 0:
            raise ValueError(f"`isolation.signature`: shape {S.shape}, expected a (residuals × faults) 0/1 matrix")
        if not np.all((S == 0) | (S == 1)):
            raise ValueError("`isolation.signature`: entries must be 0 or 1")
        p, l = S.shape
        if p > _MAX_RESIDUALS or l > _MAX_FAULTS:
            raise ValueError(f"`isolation.signature`: {p}×{l}; at most {_MAX_RESIDUALS} residuals and "
                             f"{_MAX_FAULTS} faults are supported by the lookup table")
        if np.any(S.sum(axis=0) == 0):
            raise ValueError(f"`isolation.signature`: fault column(s) {np.where(S.sum(axis=0) == 0)[0].tolist()} "
                             f"affect no residual (undetectable faults)")
        if mode not in ("strong", "weak"):
            raise ValueError(f"`isolation.mode` = {mode!r}: expected 'strong' or 'weak'")
        self.signature = S.astype(np.int64)
        self.mode = mode
        self.nearest = bool(nearest)
        self.n_residuals, self.n_faults = p, l
        self.fault_names = tuple(fault_names) if fault_names is not None else tuple(f"f{i}" for i in range(l))
        if len(self.fault_names) != l:
            raise ValueError(f"`fault_names`: {len(self.fault_names)} names for {l} faults")
        self._weights = (1 << np.arange(p)).astype(np.int64)
        cols = (self.signature * self._weights[:, None]).sum(axis=0)  # bitmask per fault
        self._build_tables(cols)

    @classmethod
    def diagonal(cls, n: int, mode: str = "strong", **kw) -> "SignatureIsolator":
        return cls(np.eye(n, dtype=int), mode=mode, **kw)

    def _build_tables(self, cols: np.ndarray) -> None:
        p, l = self.n_residuals, self.n_faults
        n_pat = 1 << p
        iso = np.zeros((n_pat, l), dtype=np.bool_)
        cand = np.zeros((n_pat, l), dtype=np.bool_)
        unexpl = np.zeros(n_pat, dtype=np.bool_)
        if self.mode == "weak":
            popcount = np.array([bin(m).count("1") for m in range(n_pat)])
            for pat in range(1, n_pat):
                exact = cols == pat
                if exact.any():
                    iso[pat] = exact
                    cand[pat] = exact
                    continue
                unexpl[pat] = True
                if self.nearest:
                    dist = popcount[np.bitwise_xor(cols, pat)]
                    best = dist == dist.min()
                    cand[pat] = best
                    if best.sum() == 1:
                        iso[pat] = best
        else:
            # minimal exact covers by increasing cardinality; the union of columns of a set is
            # the OR of their bitmasks.
            covers: dict[int, list[tuple[int, ...]]] = {}
            for size in range(1, l + 1):
                for combo in combinations(range(l), size):
                    m = 0
                    for i in combo:
                        m |= int(cols[i])
                    lst = covers.setdefault(m, [])
                    if not lst or len(lst[0]) == size:
                        lst.append(combo)
            for pat in range(1, n_pat):
                lst = covers.get(pat)
                if not lst:
                    unexpl[pat] = True
                    continue
                sets = [set(c) for c in lst]
                always = set.intersection(*sets)
                some = set.union(*sets)
                iso[pat, sorted(always)] = True
                cand[pat, sorted(some)] = True
        self._iso_table, self._cand_table, self._unexpl_table = iso, cand, unexpl
        # the same tables as index lists, for the streaming step (no array work per sample)
        self._iso_lists = tuple(tuple(np.flatnonzero(r).tolist()) for r in iso)
        self._cand_lists = tuple(tuple(np.flatnonzero(r).tolist()) for r in cand)
        self._unexpl_list = tuple(bool(b) for b in unexpl)

    # -- evaluation ------------------------------------------------------------------------
    def patterns(self, detected: np.ndarray) -> np.ndarray:
        D = np.asarray(detected, dtype=bool)
        if D.shape[-1] != self.n_residuals:
            raise ValueError(f"`detected`: last axis {D.shape[-1]}, expected {self.n_residuals} residual channels")
        return (D.astype(np.int64) * self._weights).sum(axis=-1)

    def batch(self, detected: np.ndarray) -> dict[str, np.ndarray]:
        """``detected`` (K, p) bool → ``isolated`` (K, l) bool, ``candidates`` (K, l) bool,
        ``unexplained`` (K,) bool."""
        pat = self.patterns(np.atleast_2d(detected))
        return {"isolated": self._iso_table[pat], "candidates": self._cand_table[pat],
                "unexplained": self._unexpl_table[pat]}

    def step(self, detected: np.ndarray) -> list[int]:
        """Isolated fault indices for one detection vector (p,)."""
        pat = int(self.patterns(np.asarray(detected, dtype=bool).reshape(-1)))
        return list(self._iso_lists[pat])

    def explain(self, detected: np.ndarray) -> dict[str, Any]:
        pat = int(self.patterns(np.asarray(detected, dtype=bool).reshape(-1)))
        return self.explain_pattern(pat)

    def explain_pattern(self, pattern: int) -> dict[str, Any]:
        """:meth:`explain` from a bit pattern ``Σ_j d_j 2^j`` (e.g. the evaluator's
        :meth:`~fdi_monitor.evaluation.ResidualEvaluator.step_pattern`)."""
        return {"isolated": list(self._iso_lists[pattern]), "candidates": list(self._cand_lists[pattern]),
                "unexplained": self._unexpl_list[pattern]}

    def lookup(self, pattern: int) -> tuple[list[int], list[int], bool]:
        """``(isolated, candidates, unexplained)`` for one detection bit pattern
        ``Σ_j d_j 2^j`` (e.g. from :meth:`ResidualEvaluator.step_pattern`): a table lookup.

        Raises
        ------
        IndexError
            ``pattern`` is not in ``[0, 2^p)``.
        """
        return list(self._iso_lists[pattern]), list(self._cand_lists[pattern]), self._unexpl_list[pattern]

    def lookup_batch(self, patterns: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`lookup` for a block of patterns (K,) → ``isolated`` (K, l), ``candidates``
        (K, l) booleans and ``unexplained`` (K,)."""
        P = np.asarray(patterns, dtype=np.int64)
        return self._iso_table[P], self._cand_table[P], self._unexpl_table[P]

    def to_config(self) -> dict:
        return {"signature": self.signature.tolist(), "mode": self.mode, "nearest": self.nearest}

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any] | None, n_residuals: int,
                    fault_names: Sequence[str] | None = None) -> "SignatureIsolator":
        cfg = dict(cfg or {})
        sig = cfg.get("signature", DIAGONAL)
        if isinstance(sig, str):
            if sig != DIAGONAL:
                raise ValueError(f"`isolation.signature` = {sig!r}: expected a matrix or 'diagonal'")
            sig = np.eye(n_residuals, dtype=int)
        sig = np.array(sig)
        if sig.ndim != 2 or sig.shape[0] != n_residuals:
            raise ValueError(f"`isolation.signature`: shape {sig.shape}, expected {n_residuals} rows "
                             f"(one per evaluated channel)")
        return cls(sig, mode=cfg.get("mode", "strong"), nearest=cfg.get("nearest", False),
                   fault_names=fault_names if fault_names is not None and len(fault_names) == sig.shape[1] else None)
