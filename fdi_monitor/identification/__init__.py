"""Generic multi-model identification (docs/method.md §3, §3.5): subtractive clustering, order
estimation, membership-weighted RLS/WLS, validities; data in, multi-model out.

No plant knowledge here: :mod:`dfim_fdi.identify` applies it to the DFIM simulator.
"""
from .arx import OutputStructure, coefficients, one_step_predict, realise, regressors
from .clustering import ClusteringResult, subtractive_clustering
from .evaluate import free_run, nrmse_report, one_step_prediction
from .order import OrderEstimate, aic_orders, determinant_ratios, estimate_order
from .pipeline import (IdentificationOptions, IdentificationResult, identify_global,
                       identify_multimodel, tune_radius)
from .rls import weighted_least_squares, weighted_rls

__all__ = ["OutputStructure", "coefficients", "one_step_predict", "realise", "regressors",
           "ClusteringResult", "subtractive_clustering", "free_run", "nrmse_report",
           "one_step_prediction", "OrderEstimate", "aic_orders", "determinant_ratios",
           "estimate_order", "IdentificationOptions", "IdentificationResult", "identify_global",
           "identify_multimodel", "tune_radius", "weighted_least_squares", "weighted_rls"]
