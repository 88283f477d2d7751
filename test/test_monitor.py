"""FaultMonitor with the real PI multiobserver on a small decoupled multi-model: step == batch
exactly, detection and isolation of sensor faults, monitor-file loading and its errors, the
reported fault estimate (``estimate`` section: step == batch, reset, file round trip)."""
import numpy as np
import pytest
import yaml

from fdi_monitor import metrics
from fdi_monitor.evaluation import (ActivityThreshold, DecisionLogic, FaultEstimateFilter, FixedThreshold,
                                    LowPass, ResidualEvaluator, SignatureIsolator)
from fdi_monitor.monitor import FaultMonitor, MonitorFileError, load_monitor
from fdi_monitor.multimodel import DecoupledMultiModel, GaussianValidity, LocalModel

from fdi_monitor.observers import pi_multiobserver as pi  # noqa: E402

TS = 1e-3


def _model():
    m1 = LocalModel(np.diag([0.95, 0.9]), [[0.5], [0.2]], np.eye(2), [0.1, 0.0], [])
    m2 = LocalModel(np.diag([0.96, 0.92]), [[0.4], [0.25]], np.eye(2), [0.3, -0.1], [])
    val = GaussianValidity(centres=np.array([[0.25], [0.75]]), radius=0.6, z_min=np.array([0.0]),
                           z_max=np.array([4.0]), signals=("u0",))
    return DecoupledMultiModel([m1, m2], M=0.2 * np.eye(2), sample_time=TS, validity=val,
                               output_names=("a", "b"), output_units=("rpm", "A"))


def _gains():
    return pi.PIGains.diagonal([[0.0, 0.0], [0.0, 0.0]], [0.1, 0.1], method="test")


def _data(seed=0, K=8000, faults=True):
    rng = np.random.default_rng(seed)
    mm = _model()
    u = np.repeat(rng.uniform(0.5, 3.5, size=K // 500), 500)[:, None]
    V = mm.validity.validities(u, np.zeros((K, 2)))
    f = np.zeros((K, 2))
    if faults:
        f[3000:5000, 0] = 5.0      # M f = 1.0 on output a
        f[4000:6000, 1] = -5.0     # M f = -1.0 on output b (overlaps: simultaneous faults)
    y, _ = mm.simulate(u, V, f=f)
    return np.arange(K) * TS, u, y + 0.02 * rng.normal(size=y.shape), f


def _monitor(adaptive=False, estimate_tau=None):
    obs = pi.PIMultiObserver(_model(), _gains(), validity="membership")
    est = None if estimate_tau is None else FaultEstimateFilter(2, TS, estimate_tau)
    thr = (ActivityThreshold([0.2, 0.2], [0.05, 0.05], TS, inputs=[0], smooth_tau=0.0, decay_tau=0.05)
           if adaptive else FixedThreshold([0.3, 0.3]))
    ev = ResidualEvaluator(LowPass(2, TS, tau=0.01), thr, DecisionLogic(2, k=3, n=5, release=0.8),
                           channels=("a", "b"))
    return FaultMonitor(obs, ev, SignatureIsolator.diagonal(2, "strong", fault_names=("a", "b")), estimate=est)


@pytest.mark.parametrize("adaptive,estimate_tau", [(False, None), (True, None), (True, [0.05, 0.0])])
def test_step_equals_run_batch_exactly(adaptive, estimate_tau):
    t, u, y, _ = _data()
    mon = _monitor(adaptive, estimate_tau)
    mon.reset(u[0], y[0])
    b = mon.run_batch(t, u, y)
    mon2 = _monitor(adaptive, estimate_tau)
    mon2.reset(u[0], y[0])
    steps = []
    for k in range(len(t)):
        if k == 4321:
            st = mon2.get_state()
            mon2 = _monitor(adaptive, estimate_tau)
            mon2.set_state(st)
        steps.append(mon2.step(t[k], u[k], y[k]))
    for name in ("f_hat", "fault_signal", "fault_estimate", "evaluation", "threshold", "detected", "level"):
        assert np.array_equal(np.array([getattr(s, name) for s in steps]), getattr(b, name)), name
    assert [s.isolated for s in steps] == [np.flatnonzero(r).tolist() for r in b.isolated]
    assert b[4500].isolated == steps[4500].isolated


def test_detects_and_isolates_simultaneous_sensor_faults():
    t, u, y, f = _data()
    mon = _monitor()
    mon.reset(u[0], y[0])
    b = mon.run_batch(t, u, y)
    active = f != 0
    assert metrics.detection_delay(t, b.detected[:, 0], 3.0, 5.0) < 0.2
    assert metrics.detection_delay(t, b.detected[:, 1], 4.0, 6.0) < 0.2
    fa = metrics.false_alarms(t, b.detected, active, grace=0.3)
    assert fa["episodes"].tolist() == [0, 0]
    settled = np.ones(len(t), dtype=bool)
    for e in (3000, 4000, 5000, 6000):
        settled[e:e + 300] = False
    acc = metrics.isolation_accuracy(b.isolated, active, settled)
    assert acc["exact"] > 0.99
    # both faults present at once → both isolated (strong isolation)
    assert b[4800].isolated == [0, 1]
    nr = metrics.fault_estimate_nrmse(f[3500:5000, 0], b.f_hat[3500:5000, 0])
    assert nr[0] < 0.1


def _write_files(tmp_path, evaluation=None):
    _model().save(tmp_path / "model.yaml")
    _gains().save(tmp_path / "gains.yaml")
    cfg = {"format": "fdi_monitor/monitor", "format_version": 1, "channels": ["a", "b"],
           "observer": {"kind": "pi_multiobserver", "model": "model.yaml", "gains": "gains.yaml",
                        "validity": "membership"},
           "evaluation": evaluation or {"signal": "lowpass", "tau": 0.01, "thresholds": [0.3, 0.3],
                                        "persistence": {"k": 3, "n": 5}, "hysteresis": 0.8},
           "isolation": {"signature": [[1, 0], [0, 1]], "mode": "strong"}}
    (tmp_path / "sub").mkdir()
    path = tmp_path / "sub" / "monitor.yaml"
    cfg["observer"]["model"] = "../model.yaml"
    cfg["observer"]["gains"] = "../gains.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path, cfg


def test_load_monitor_file_matches_programmatic_monitor(tmp_path):
    path, _ = _write_files(tmp_path)
    mon = load_monitor(path)
    t, u, y, _ = _data(1)
    mon.reset(u[0], y[0])
    b1 = mon.run_batch(t, u, y)
    ref = _monitor()
    ref.reset(u[0], y[0])
    b2 = ref.run_batch(t, u, y)
    assert np.array_equal(b1.detected, b2.detected) and np.array_equal(b1.evaluation, b2.evaluation)
    assert mon.channels == ("a", "b")
    # to_config round trip gives the same evaluation
    mon2, _ = _reloaded(path, mon)
    mon2.reset(u[0], y[0])
    assert np.array_equal(mon2.run_batch(t, u, y).evaluation, b1.evaluation)


def _reloaded(path, mon):
    """The monitor file at ``path`` updated with ``mon.to_config()`` and loaded again."""
    cfg = yaml.safe_load(path.read_text())
    cfg.update(mon.to_config())
    path.write_text(yaml.safe_dump(cfg))
    return load_monitor(path), cfg


def test_monitor_file_errors_name_the_key(tmp_path):
    path, cfg = _write_files(tmp_path)
    for mutate, match in [(lambda c: c.update(format="x"), "format"),
                          (lambda c: c.update(channels=[]), "channels"),
                          (lambda c: c["evaluation"].update(thresholds=[1.0]), "thresholds"),
                          (lambda c: c["evaluation"].update(signal="median"), "evaluation.signal"),
                          (lambda c: c["isolation"].update(mode="medium"), "isolation.mode"),
                          (lambda c: c["evaluation"].update(source="nope"), "source")]:
        bad = yaml.safe_load(yaml.safe_dump(cfg))
        mutate(bad)
        path.write_text(yaml.safe_dump(bad))
        with pytest.raises((MonitorFileError, ValueError), match=match):
            load_monitor(path)
    with pytest.raises(MonitorFileError, match="cannot read"):
        load_monitor(tmp_path / "missing.yaml")


# -- the reported fault estimate (``estimate`` section) ------------------------------------
def test_fault_estimate_is_fault_signal_without_estimate_section():
    t, u, y, _ = _data(2, K=3000)
    mon = _monitor()
    mon.reset(u[0], y[0])
    b = mon.run_batch(t, u, y)
    assert b.fault_estimate.shape == b.fault_signal.shape
    assert np.array_equal(b.fault_estimate, b.fault_signal)
    mon.reset(u[0], y[0])
    s = mon.step(t[0], u[0], y[0])
    assert np.array_equal(s.fault_estimate, s.fault_signal)
    assert "estimate" not in mon.to_config() and "estimate" not in mon.get_state()


def test_fault_estimate_is_the_signed_low_pass_of_the_fault_signal():
    from scipy.signal import lfilter

    t, u, y, f = _data(3)
    tau = [0.05, 0.0]
    mon = _monitor(estimate_tau=tau)
    mon.reset(u[0], y[0])
    b = mon.run_batch(t, u, y)
    a = np.exp(-TS / tau[0])
    # zero initial state after reset (the evaluation low pass's warm start)
    ref = lfilter([1 - a], [1, -a], b.fault_signal[:, 0])
    assert np.max(np.abs(b.fault_estimate[:, 0] - ref)) <= 1e-12
    assert np.array_equal(b.fault_estimate[:, 1], b.fault_signal[:, 1])   # τ = 0: passed through
    assert not np.array_equal(b.fault_estimate[:, 0], b.fault_signal[:, 0])   # τ > 0: filtered
    # the evaluation does not read the reported estimate: detections are unchanged
    plain = _monitor()
    plain.reset(u[0], y[0])
    bp = plain.run_batch(t, u, y)
    assert np.array_equal(bp.detected, b.detected) and np.array_equal(bp.evaluation, b.evaluation)


def test_fault_estimate_filter_trades_a_small_lag_for_much_less_noise():
    # a slow sinusoidal fault seen through white estimation noise (the raw M f̂ on the DFIM)
    rng = np.random.default_rng(7)
    t = np.arange(20000) * TS
    f = np.sin(2 * np.pi * 0.1 * t)
    raw = f + 0.3 * rng.normal(size=t.size)
    est = FaultEstimateFilter(1, TS, 0.05).batch(raw[:, None])[:, 0]
    m = t >= 1.0
    nr_raw = metrics.fault_estimate_nrmse(f[m], raw[m])[0]
    nr_est = metrics.fault_estimate_nrmse(f[m], est[m])[0]
    assert nr_est < 0.25 * nr_raw
    # a long τ lags too much: the error grows again (why τ is chosen on data, docs/seed000.md)
    slow = FaultEstimateFilter(1, TS, 2.0).batch(raw[:, None])[:, 0]
    assert metrics.fault_estimate_nrmse(f[m], slow[m])[0] > 2 * nr_est


def test_reset_restarts_the_fault_estimate_filter():
    t, u, y, _ = _data(5, K=4000)
    mon = _monitor(estimate_tau=0.05)
    mon.reset(u[0], y[0])
    first = mon.run_batch(t, u, y)
    assert np.any(mon.estimate.get_state()["y"])
    mon.reset(u[0], y[0])
    assert mon.estimate.get_state()["y"] == [0.0, 0.0]
    again = mon.run_batch(t, u, y)
    assert np.array_equal(first.fault_estimate, again.fault_estimate)
    # the first step after a reset is (1 − a) × the fault signal (zero state)
    mon.reset(u[0], y[0])
    s = mon.step(t[0], u[0], y[0])
    a = np.exp(-TS / 0.05)
    assert np.array_equal(s.fault_estimate, a * 0.0 + (1.0 - a) * s.fault_signal)
    # a state without the filter's entry is refused rather than half restored
    with pytest.raises(ValueError, match="estimate"):
        mon.set_state({k: v for k, v in mon.get_state().items() if k != "estimate"})


def test_estimate_section_round_trips_through_the_monitor_file(tmp_path):
    path, cfg = _write_files(tmp_path)
    cfg["estimate"] = {"lowpass_tau": [0.05, 0.02]}
    path.write_text(yaml.safe_dump(cfg))
    mon = load_monitor(path)
    assert mon.to_config()["estimate"] == {"lowpass_tau": [0.05, 0.02]}
    t, u, y, _ = _data(6, K=4000)
    mon.reset(u[0], y[0])
    b1 = mon.run_batch(t, u, y)
    ref = _monitor(estimate_tau=[0.05, 0.02])
    ref.reset(u[0], y[0])
    assert np.array_equal(ref.run_batch(t, u, y).fault_estimate, b1.fault_estimate)
    mon2, cfg2 = _reloaded(path, mon)
    mon2.reset(u[0], y[0])
    assert np.array_equal(mon2.run_batch(t, u, y).fault_estimate, b1.fault_estimate)
    # a single τ applies to every channel
    cfg2["estimate"] = {"lowpass_tau": 0.05}
    path.write_text(yaml.safe_dump(cfg2))
    assert load_monitor(path).estimate.lowpass_tau.tolist() == [0.05, 0.05]


@pytest.mark.parametrize("section,match", [({"lowpass_tau": -0.1}, "estimate.lowpass_tau"),
                                           ({"lowpass_tau": [0.1, 0.1, 0.1]}, "estimate.lowpass_tau"),
                                           ({"lowpass_tau": "fast"}, "estimate.lowpass_tau"),
                                           ({"tau": 0.2}, "unknown key"),
                                           ({}, "estimate.lowpass_tau"),
                                           (0.2, "estimate")])
def test_estimate_section_errors_name_the_key(tmp_path, section, match):
    path, cfg = _write_files(tmp_path)
    cfg["estimate"] = section
    path.write_text(yaml.safe_dump(cfg))
    with pytest.raises(MonitorFileError, match=match):
        load_monitor(path)


def test_fault_estimate_filter_checks_its_arguments():
    with pytest.raises(ValueError, match="n_channels"):
        FaultEstimateFilter(0, TS, 0.1)
    with pytest.raises(ValueError, match="sample_time"):
        FaultEstimateFilter(2, 0.0, 0.1)
    with pytest.raises(ValueError, match="lowpass_tau"):
        FaultEstimateFilter(2, TS, [0.1, float("nan")])
    with pytest.raises(ValueError, match=r"expected \(K, 2\)"):
        FaultEstimateFilter(2, TS, 0.1).batch(np.zeros((4, 3)))
    obs = pi.PIMultiObserver(_model(), _gains(), validity="membership")
    ev = ResidualEvaluator(LowPass(2, TS, tau=0.01), FixedThreshold([0.3, 0.3]))
    with pytest.raises(ValueError, match="`estimate`: 3 channels"):
        FaultMonitor(obs, ev, estimate=FaultEstimateFilter(3, TS, 0.1))
    with pytest.raises(ValueError, match="`estimate`: sample time"):
        FaultMonitor(obs, ev, estimate=FaultEstimateFilter(2, 2 * TS, 0.1))
    with pytest.raises(TypeError, match="`estimate`"):
        FaultMonitor(obs, ev, estimate={"lowpass_tau": 0.1})
