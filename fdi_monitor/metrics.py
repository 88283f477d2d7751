"""Evaluation metrics (SPEC A.8 for NRMSE; detection metrics are added by the evaluation layer).

Pure numpy: no ROS, no files.
"""
from __future__ import annotations

import numpy as np

__all__ = ["nrmse"]


def nrmse(y: np.ndarray, y_hat: np.ndarray, axis: int = 0) -> np.ndarray:
    """``sqrt(Σ (y − ŷ)² / Σ y²)`` per column (SPEC A.8, the Tunisian multi-model papers' form).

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
