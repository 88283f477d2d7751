"""Residual evaluation and isolation (generic core; paper [DFIM], docs/seed000.md).

Pipeline per sample: fault signal (observer output, ``p`` channels)
→ :mod:`signals` (abs, moving RMS, low pass, Narendra index, CUSUM; optional pre-filter)
→ :mod:`thresholds` (fixed, or rising with input activity; optionally widened while the fault
  signal's noise is above its calibrated level; calibrated from fault-free data)
→ :mod:`decision` (hysteresis, k-of-n persistence, latching, OK/WARN/ERROR level)
→ :mod:`isolation` (fault-signature matrix, strong or weak).

Beside the pipeline, :mod:`estimate` turns the fault signal into the *reported* fault
estimate (a signed low pass, or :mod:`jump_estimate`'s segment means from located jumps of the
residual), distinct from what the evaluation tests.

Every stage has a streaming ``step`` and a ``batch`` that run the same compiled kernel, so
both paths give identical numbers.  No ROS, no files.
"""
from .decision import DecisionLogic
from .estimate import FaultEstimateFilter
from .jump_estimate import JumpTrackingEstimate
from .evaluator import EvaluationResult, ResidualEvaluator
from .isolation import SignatureIsolator
from .signals import (SIGNAL_KINDS, Absolute, Cusum, EvaluationSignal, LowPass, MovingRMS, Narendra,
                      signal_from_config)
from .thresholds import (ActivityThreshold, FixedThreshold, NoiseAdaptation, calibrate_activity, calibrate_kmax,
                         calibrate_noise_level, calibrate_quantile, threshold_from_config)

__all__ = ["DecisionLogic", "EvaluationResult", "FaultEstimateFilter", "JumpTrackingEstimate", "ResidualEvaluator", "SignatureIsolator",
           "SIGNAL_KINDS", "Absolute", "Cusum", "EvaluationSignal", "LowPass", "MovingRMS", "Narendra",
           "signal_from_config", "ActivityThreshold", "FixedThreshold", "calibrate_activity",
           "calibrate_kmax", "calibrate_noise_level", "calibrate_quantile", "NoiseAdaptation",
           "threshold_from_config"]
