"""A real fault monitor small enough for pipeline tests: the PI multiobserver and its
evaluation on a two-output, two-model decoupled multi-model (1 kHz)."""
import numpy as np

TS = 1e-3


def small_monitor():
    """``(FaultMonitor, DecoupledMultiModel)``: fixed thresholds 0.3, low pass 10 ms,
    3-of-5 persistence, strong diagonal signatures."""
    from fdi_monitor.evaluation import (DecisionLogic, FixedThreshold, LowPass, ResidualEvaluator,
                                        SignatureIsolator)
    from fdi_monitor.monitor import FaultMonitor
    from fdi_monitor.multimodel import DecoupledMultiModel, GaussianValidity, LocalModel
    from fdi_monitor.observers import pi_multiobserver as pi

    m1 = LocalModel(np.diag([0.95, 0.9]), [[0.5], [0.2]], np.eye(2), [0.1, 0.0], [])
    m2 = LocalModel(np.diag([0.96, 0.92]), [[0.4], [0.25]], np.eye(2), [0.3, -0.1], [])
    val = GaussianValidity(centres=np.array([[0.25], [0.75]]), radius=0.6, z_min=np.array([0.0]),
                           z_max=np.array([4.0]), signals=("u0",))
    mm = DecoupledMultiModel([m1, m2], M=0.2 * np.eye(2), sample_time=TS, validity=val,
                             output_names=("a", "b"), output_units=("rpm", "A"))
    obs = pi.PIMultiObserver(mm, pi.PIGains.diagonal([[0.0, 0.0], [0.0, 0.0]], [0.1, 0.1]),
                             validity="membership")
    ev = ResidualEvaluator(LowPass(2, TS, tau=0.01), FixedThreshold([0.3, 0.3]),
                           DecisionLogic(2, k=3, n=5, release=0.8), channels=("a", "b"))
    return FaultMonitor(obs, ev, SignatureIsolator.diagonal(2, "strong", fault_names=("a", "b"))), mm
