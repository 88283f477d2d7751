"""The seed-001 study without files: the three observer designs, fault RMSE, the
discretisation check and the detection study on the nonlinear satellite (paper [SAT];
docs/method.md §5).

:mod:`satellite_fdi.reproduce` runs these and writes tables, figures and design files;
:mod:`satellite_fdi.configs` uses them to write the shipped ``config/satellite_*.yaml``.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from fdi_monitor.observers.descriptor import DescriptorObserver
from fdi_monitor.synthesis.descriptor_lmi import design_descriptor_observer
from satellite_fdi.faults import eq31_scenario
from satellite_fdi.model import CHANNELS
from satellite_fdi.params import SatelliteParameters
from satellite_fdi.plant import SatellitePlant

__all__ = ["OBSERVERS", "LABELS", "design_all", "fault_rmse", "run_observer", "detection_study",
           "FAULT_ONSETS", "plain", "simulate", "discretisation_study", "ts_exactness"]

#: name -> (structure, q) of the three observers compared (docs/method.md §5.9)
OBSERVERS = {"pmid_q1": ("pmid", 1), "pmid_q2": ("pmid", 2), "pd": ("pd", 1)}
LABELS = {"pmid_q1": "PMID q=1", "pmid_q2": "PMID q=2", "pd": "PD (corrected)"}
#: first time each eq. (31) component is non-zero (s)
FAULT_ONSETS = {"x": 60.0, "y": 30.0, "z": 40.0}

T_SKIP = 10.0          # the first 10 s hold the x̂(0) = 0 transient (docs/method.md §5.9)
T_EXCLUDE = 3.0        # seconds excluded after each jump
RMSE_LIMIT = 0.02      # N·m, the accuracy docs/seed001.md requires of PMID q = 1 (excluding jumps)


def design_all(model, radius: float = 20.0, rho_d: float = 1.0, performance: str = "state") -> dict:
    """Design the three observers of :data:`OBSERVERS`; returns ``{name: (gains, cert)}``."""
    return {name: design_descriptor_observer(model, s, q, rho_d=rho_d, radius=radius,
                                             performance=performance)
            for name, (s, q) in OBSERVERS.items()}


def fault_rmse(t: np.ndarray, f_hat: np.ndarray, f: np.ndarray, t_min: float = T_SKIP,
               jumps: tuple = (), exclude: float = T_EXCLUDE) -> list[float]:
    """Per-axis RMSE of ``f_hat − f`` over ``t ≥ t_min`` without ``[t_j, t_j + exclude]``."""
    mask = t >= t_min
    for tj in jumps:
        mask &= ~((t >= tj) & (t <= tj + exclude))
    e = np.asarray(f_hat)[mask] - np.asarray(f)[mask]
    return np.sqrt(np.mean(e ** 2, axis=0)).tolist()


def run_observer(model, gains, rec, sample_time: float, substeps: int = 1):
    """Run a fresh observer (``x̂(0) = 0``, docs/method.md §5.1) over a plant record (batch path)."""
    obs = DescriptorObserver(model, gains, sample_time, substeps=substeps)
    return obs.run_batch(rec.u, rec.y)


def simulate(duration: float, noise: float, seed: int, faults=True, dt: float = 0.002,
             sample_time: float = 0.002):
    """Closed-loop satellite run of ``duration`` s (eq. (31) faults unless ``faults=False``)."""
    params = SatelliteParameters(gyro_noise_std=noise, seed=seed, dt=dt, sample_time=sample_time)
    plant = SatellitePlant(params, eq31_scenario() if faults else None)
    return plant.run(duration)


def ts_exactness(model, params: SatelliteParameters, n: int = 20000, seed: int = 0) -> dict:
    """Largest error of the T-S model against the nonlinear dynamics inside the box and at 2×."""
    rng = np.random.default_rng(seed)
    J = params.inertia()
    hw = np.asarray(params.h_w)
    W = rng.uniform(-0.2, 0.2, size=(n, 3))
    A = np.asarray(model.A)
    wts = model.weights(W)
    fts = np.einsum("ki,iab,kb->ka", wts, A, W)
    fnl = -np.linalg.solve(J, np.cross(W, W @ J.T + hw).T).T
    out = W * 2.0    # outside the box the weights saturate: approximate
    wo = model.weights(out)
    fo_ts = np.einsum("ki,iab,kb->ka", wo, A, out)
    fo_nl = -np.linalg.solve(J, np.cross(out, out @ J.T + hw).T).T
    return {"samples": n, "max_abs_error_inside": float(np.abs(fts - fnl).max()),
            "max_abs_f_inside": float(np.abs(fnl).max()),
            "max_abs_error_outside_2x": float(np.abs(fo_ts - fo_nl).max())}


def discretisation_study(model, designs: dict, duration: float, fine_dt: float = 1e-4,
                         coarse_ts: float = 0.002) -> dict:
    """2 ms streaming observer vs a 0.1 ms reference on the same (fine-step) plant run.

    The plant is simulated with RK4 at ``fine_dt`` and sampled every ``fine_dt``; the
    reference observer runs on every sample, the streaming one on every ``coarse_ts`` sample.
    Also compares 1 vs 10 RK4 substeps on the coarse data (integration error alone).
    """
    rec = simulate(duration, 0.0, 1, True, dt=fine_dt, sample_time=fine_dt)
    dec = int(round(coarse_ts / fine_dt))
    out = {"fine_dt_s": fine_dt, "coarse_sample_time_s": coarse_ts, "duration_s": duration}
    idx = np.arange(0, len(rec), dec)
    t = rec.t[idx]
    for name, (gains, _) in designs.items():
        ref = run_observer(model, gains, rec, fine_dt).f_hat[idx]
        cu, cy = rec.u[idx], rec.y[idx]
        obs1 = DescriptorObserver(model, gains, coarse_ts, substeps=1).run_batch(cu, cy).f_hat
        obs10 = DescriptorObserver(model, gains, coarse_ts, substeps=10).run_batch(cu, cy).f_hat
        m = t >= T_SKIP
        out[name] = {
            "max_abs_diff_vs_fine_Nm": np.abs(obs1 - ref)[m].max(axis=0).tolist(),
            "rms_diff_vs_fine_Nm": np.sqrt(np.mean((obs1 - ref)[m] ** 2, axis=0)).tolist(),
            "max_abs_diff_1_vs_10_substeps_Nm": np.abs(obs1 - obs10)[m].max(axis=0).tolist(),
            "rmse_vs_truth_coarse_Nm": fault_rmse(t, obs1, rec.fault[idx]),
            "rmse_vs_truth_fine_Nm": fault_rmse(t, ref, rec.fault[idx]),
        }
    return out


def detection_study(model, gains, fault_free_s: float, faulty_s: float, noise: float = 1e-4,
                    tau: float = 1.0, factor: float = 2.5, persistence=(3, 5),
                    calibration_seeds=(101, 102, 103), validation_seeds=(201, 202, 203),
                    faulty_seed: int = 13, startup_runs: int = 40) -> tuple[dict, dict, Any]:
    """Thresholds from fault-free data, false alarms on independent fault-free data, and
    detection/isolation on the eq. (31) run (PMID observer, ``fault_signal = f̂_a``).

    The monitor is the generic :class:`fdi_monitor.monitor.FaultMonitor`: low-pass
    evaluation ``|LP_τ(f̂_a)|`` of the fault estimate, thresholds ``factor ×`` the maximum
    over the fault-free calibration runs (:func:`~fdi_monitor.evaluation.calibrate_kmax`),
    k-of-n persistence, diagonal signature; observer warm start from the first sample.
    Every fault-free run lasts ``fault_free_s`` with gyro noise ``noise`` and the orbital
    disturbance (which the fault estimate contains: ``D = F``); calibration and validation
    use disjoint noise seeds.  ``factor`` = 2.5 (not docs/method.md §4.9's 1.5): the observer's start
    transient after a warm start from one noisy gyro sample has a heavy tail on the z axis,
    whose fault-free level is only ~1e-3 N·m; ``startup_runs`` independent 5-s starts
    (seeds 1000…) check it.

    Returns ``(result, evaluation_config, (faulty_record, faulty_monitor_batch))``.
    """
    from fdi_monitor.evaluation import (DecisionLogic, FixedThreshold, LowPass, ResidualEvaluator,
                                        SignatureIsolator, calibrate_kmax)
    from fdi_monitor.monitor import FaultMonitor

    Ts = 0.002
    k_req, n_win = persistence

    def monitor(thresholds):
        ev = ResidualEvaluator(LowPass(3, Ts, tau), FixedThreshold(thresholds),
                               DecisionLogic(3, k=k_req, n=n_win), CHANNELS)
        return FaultMonitor(DescriptorObserver(model, gains, Ts), ev,
                            SignatureIsolator.diagonal(3, fault_names=CHANNELS))

    def run(mon, rec):
        mon.reset(rec.u[0], rec.y[0])
        return mon.run_batch(rec.t, rec.u, rec.y)

    probe = monitor(np.ones(3))
    stats = [run(probe, simulate(fault_free_s, noise, sd, faults=False)).evaluation
             for sd in calibration_seeds]
    thr = calibrate_kmax(stats, factor)
    mon = monitor(thr)
    validation = []
    for sd in validation_seeds:
        bv = run(mon, simulate(fault_free_s, noise, sd, faults=False))
        validation.append({"seed": sd, "duration_s": fault_free_s,
                           "false_alarm_samples": bv.detected.sum(axis=0).astype(int).tolist(),
                           "max_statistic_over_threshold": (bv.evaluation.max(axis=0) / thr).tolist()})
    start_max = []
    for sd in range(1000, 1000 + int(startup_runs)):
        bs = run(mon, simulate(5.0, noise, sd, faults=False))
        start_max.append(bs.evaluation.max(axis=0) / thr)
    start_max = np.array(start_max).reshape(-1, 3)
    rec = simulate(faulty_s, noise, faulty_seed, faults=True)
    bf = run(mon, rec)
    det = {}
    for j, ch in enumerate(CHANNELS):
        onset = FAULT_ONSETS[ch]
        if onset >= faulty_s:
            continue
        before = (rec.t < onset) & bf.detected[:, j]
        after = np.flatnonzero((rec.t >= onset) & bf.detected[:, j])
        first = float(rec.t[after[0]]) if after.size else None
        det[ch] = {"onset_s": onset, "first_detection_s": first,
                   "delay_s": None if first is None else first - onset,
                   "false_alarm_samples_before_onset": int(before.sum()),
                   # fraction of the samples where the true fault exceeds the threshold
                   # (f_y returns to 0 after 80 s, so "after onset" would be misleading)
                   "detected_fraction_while_fault_above_threshold":
                       float(bf.detected[np.abs(rec.fault[:, j]) > thr[j], j].mean())}
    # isolation: fraction of samples (t ≥ 10 s) whose isolated set equals the set of channels
    # whose true fault magnitude exceeds the threshold
    active = np.abs(rec.fault) > thr[None, :]
    iso_ok = float(np.mean(np.all(bf.isolated == active, axis=1)[rec.t >= T_SKIP]))
    result = {"observer": "pmid_q1", "gyro_noise_std": noise, "signal": "lowpass", "tau_s": tau,
              "calibration": {"rule": f"{factor} x max over fault-free runs",
                              "duration_s_each": fault_free_s, "seeds": list(calibration_seeds)},
              "thresholds_Nm": thr.tolist(),
              "fault_free_max_statistic_Nm": np.max([s.max(axis=0) for s in stats], axis=0).tolist(),
              "persistence": {"k": k_req, "n": n_win},
              "validation": validation,
              "startup_check": {"runs": int(startup_runs), "duration_s_each": 5.0,
                                "seeds": f"1000..{999 + int(startup_runs)}",
                                "max_statistic_over_threshold": start_max.max(axis=0).tolist()
                                if start_max.size else None,
                                "runs_with_alarm": int(np.sum(np.any(start_max >= 1.0, axis=1)))},
              "validation_false_alarm_samples_total": int(sum(sum(v["false_alarm_samples"])
                                                              for v in validation)),
              "faulty_run": {"duration_s": faulty_s, "seed": faulty_seed, "channels": det,
                             "isolation_agreement_fraction_t_ge_10s": iso_ok}}
    ev_cfg = {"source": "fault_signal", "signal": "lowpass", "tau": tau, "thresholds": thr.tolist(),
              "persistence": {"k": k_req, "n": n_win}}
    return result, ev_cfg, (rec, bf)


def plain(obj):
    """Plain Python for JSON/YAML: numpy arrays and scalars to lists and numbers, complex as
    ``[re, im]``, non-finite floats as text (``"inf"``, ``"nan"``)."""
    if isinstance(obj, dict):
        return {str(k): plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return plain(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else str(v)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, complex):
        return [obj.real, obj.imag]
    return obj
