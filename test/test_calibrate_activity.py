"""``fdi-monitor calibrate --threshold activity``: thresholds that rise with input activity,
calibrated for a false-alarm rate on fault-free records, checked on held-out records, written in
the monitor file form that ``load_monitor`` reads.

The plant is synthetic: one input, two outputs, first-order dynamics slower than the model's
but with the same static gain, so every input step drives a model-mismatch transient into the
fault signal ``M f̂`` and steady state leaves none (the situation the adaptive threshold is for).
"""
import numpy as np
import pytest
import yaml

from fdi_monitor.bag import BagWriter
from fdi_monitor.bag.columns import encode_columns
from fdi_monitor.cli import main
from fdi_monitor.evaluation.thresholds import ActivityThreshold
from fdi_monitor.monitor import load_monitor
from fdi_monitor.multimodel import DecoupledMultiModel, GaussianValidity, LocalModel
from fdi_monitor.plaindata import write_yaml
from fdi_monitor.workflow.calibrate import ActivitySettings, calibrate_monitor, count_alarms
from fdi_monitor.workflow.identify import WorkflowError
from fdi_monitor.workflow.records import Record, Signal

TS = 0.01
GAIN = np.array([1.0, 2.0])            # static gain of both plant and model
A_PLANT, A_MODEL = np.array([0.97, 0.95]), np.array([0.95, 0.92])
INPUTS = [Signal("/u", "vector.x", "u", "V")]
OUTPUTS = [Signal("/y", "vector.x", "y0", "m"), Signal("/y", "vector.y", "y1", "m")]
RATE = 0.5   # alarms per hour


def _record(seed: int, seconds: float = 120.0) -> Record:
    """Piecewise-constant input (levels U[0, 1] held U[0.5, 5] s), the slower plant, sensor noise."""
    rng = np.random.default_rng(seed)
    K = int(round(seconds / TS))
    u = np.empty(K)
    k = 0
    while k < K:
        n = int(rng.uniform(0.5, 5.0) / TS)
        u[k:k + n] = rng.uniform(0.0, 1.0)
        k += n
    x = np.zeros((K, 2))
    x[0] = GAIN * u[0]
    for k in range(K - 1):
        x[k + 1] = A_PLANT * x[k] + (1 - A_PLANT) * GAIN * u[k]
    y = x + 0.01 * rng.standard_normal((K, 2))
    return Record(f"synthetic_{seed}", np.arange(K) * TS, u[:, None], y, 0, TS)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """Model (one local model: the faster dynamics) and its gains from ``design pi``."""
    d = tmp_path_factory.mktemp("calibrate_activity")
    model = DecoupledMultiModel(
        models=[LocalModel(A=np.diag(A_MODEL), B=((1 - A_MODEL) * GAIN)[:, None], C=np.eye(2), D=np.zeros(2),
                           E=np.zeros((2, 2)))],
        M=np.eye(2), sample_time=TS, output_names=("y0", "y1"), input_names=("u",),
        validity=GaussianValidity(centres=np.array([[0.5]]), radius=0.5, z_min=np.array([0.0]),
                                  z_max=np.array([1.0]), signals=("u0",)))
    model.save(d / "model.yaml")
    assert main(["design", "pi", "--model", str(d / "model.yaml"), "--out", str(d / "gains.yaml")]) == 0
    return d


@pytest.fixture(scope="module")
def calibrated(files):
    records = [_record(s) for s in range(4)]
    out = {}
    for kind in ("activity", "fixed"):
        path = files / f"monitor_{kind}.yaml"
        c = calibrate_monitor(files / "model.yaml", files / "gains.yaml", records, RATE, path, INPUTS, OUTPUTS,
                              tau=0.05, block_s=2.0, threshold=kind,
                              activity=ActivitySettings(inputs=(0,)) if kind == "activity" else None)
        write_yaml(path, c.document)
        out[kind] = (path, c)
    return out


def _alarms(monitor, record, skip_s=1.0):
    monitor.reset(record.u[0], record.y[0])
    b = monitor.run_batch(record.t, record.u, record.y)
    n0 = int(round(skip_s / TS))
    return b, count_alarms(np.asarray(b.evaluation)[n0:] / np.asarray(b.threshold)[n0:], np.ones(2))[0]


def test_activity_thresholds_rise_with_input_activity_and_are_read_back(calibrated):
    path, c = calibrated["activity"]
    doc = yaml.safe_load(path.read_text())
    ad = doc["evaluation"]["adaptive"]
    assert ad["inputs"] == [0] and ad["smooth_tau"] == pytest.approx(5 * TS)
    assert all(g > 0 for g in ad["gain"]) and len(ad["decay_tau"]) == 2
    assert doc["evaluation"]["thresholds"] == pytest.approx(c.thresholds.tolist())
    monitor = load_monitor(path)
    assert isinstance(monitor.evaluator.threshold, ActivityThreshold)
    held = _record(100)
    b, _ = _alarms(monitor, held)
    T = np.asarray(b.threshold)
    # just after an input step the threshold is well above its value in steady state (2 s on)
    steps = np.flatnonzero(np.abs(np.diff(held.u[:, 0])) > 0.2) + 1
    steady = np.ones(len(held.t), dtype=bool)
    for k in steps:
        steady[k:k + int(2.0 / TS)] = False
    after = T[steps + 1]
    assert np.all(after.mean(axis=0) > 3 * T[steady].mean(axis=0))
    np.testing.assert_allclose(T[steady].min(axis=0), doc["evaluation"]["thresholds"], rtol=1e-3)


def test_rate_met_on_held_out_records_with_the_cross_validation_report(calibrated):
    path, c = calibrated["activity"]
    ach = c.report["cross_validation"]["achieved"]
    assert ach["alarms"] == 0 and ach["hours"] == pytest.approx(4 * 119 / 3600)
    lo, hi = ach["ci95_per_hour"]
    assert lo == 0 and RATE < hi
    assert len(c.report["cross_validation"]["folds"]) == 4
    assert all(len(f["gain"]) == 2 and len(f["decay_tau"]) == 2 for f in c.report["cross_validation"]["folds"])
    monitor = load_monitor(path)
    assert sum(_alarms(monitor, _record(s))[1] for s in range(200, 205)) == 0   # 10 held-out minutes


def test_activity_detects_a_fault_the_fixed_threshold_misses(calibrated):
    act, fixed = (load_monitor(calibrated[k][0]) for k in ("activity", "fixed"))
    base_act = np.array(calibrated["activity"][1].thresholds)
    h_fixed = np.array(calibrated["fixed"][1].thresholds)
    assert np.all(base_act < 0.5 * h_fixed)     # the floor sits well below the fixed level
    # a sensor step of 2x the activity floor on y1, starting in a steady stretch
    rec = _record(300)
    du = np.abs(np.diff(rec.u[:, 0])) > 0
    quiet = next(k for k in range(200, len(du) - 300) if not du[k - 200:k + 200].any())
    y = rec.y.copy()
    y[quiet:, 1] += 2.0 * base_act[1]
    faulty = Record(rec.bag, rec.t, rec.u, y, 0, TS)
    window = slice(quiet, quiet + 200)
    b_act, _ = _alarms(act, faulty)
    b_fix, _ = _alarms(fixed, faulty)
    assert np.asarray(b_act.detected)[window, 1].any()
    assert not np.asarray(b_fix.detected)[window, 1].any()


def test_activity_settings_are_checked_at_the_boundary(files):
    rec = [_record(0, 30.0), _record(1, 30.0)]
    with pytest.raises(WorkflowError, match="activity inputs"):
        calibrate_monitor(files / "model.yaml", files / "gains.yaml", rec, RATE, files / "m.yaml", INPUTS, OUTPUTS,
                          block_s=2.0, threshold="activity", activity=ActivitySettings(inputs=(3,)))
    with pytest.raises(WorkflowError, match="threshold"):
        calibrate_monitor(files / "model.yaml", files / "gains.yaml", rec, RATE, files / "m.yaml", INPUTS, OUTPUTS,
                          threshold="adaptive")


def _write_bag(path, record: Record) -> str:
    """``record`` as a rosbag2 MCAP bag: /u (vector.x) and /y (vector.x, vector.y), stamped."""
    stamp = 1_700_000_000 * 10**9 + np.round(record.t * 1e9).astype(np.int64)
    with BagWriter(path) as w:
        for topic, values, fields in (("/u", record.u, ("vector.x",)), ("/y", record.y, ("vector.x", "vector.y"))):
            c = w.add_topic(topic, "geometry_msgs/msg/Vector3Stamped")
            for t, d in zip(stamp, encode_columns("geometry_msgs/msg/Vector3Stamped", "", stamp, values, fields)):
                w.write(c, int(t), d)
    return str(path)


def test_the_command_writes_an_activity_monitor_from_bags(files, capsys):
    bags = [_write_bag(files / f"bag_{s}", _record(s, 40.0)) for s in (10, 11)]
    out = files / "cli_monitor.yaml"
    args = ["calibrate", "--model", str(files / "model.yaml"), "--gains", str(files / "gains.yaml"), "--bags", *bags,
            "--far", "1", "--block", "2", "--tau", "0.05", "--out", str(out)]
    # the model of this test carries no bag mapping: the command says so
    assert main([*args, "--threshold", "activity"]) == 2
    assert "signal mapping" in capsys.readouterr().err
    model = DecoupledMultiModel.load(files / "model.yaml")
    model.provenance = {"io": {"inputs": [s.to_dict() for s in INPUTS], "outputs": [s.to_dict() for s in OUTPUTS]}}
    model.save(files / "model.yaml")
    assert main([*args, "--threshold", "activity", "--activity-inputs", "u", "--decay-grid", "0.2", "0.8"]) == 0
    printed = capsys.readouterr().out
    assert "activity thresholds base" in printed and "held-out (leave one bag out)" in printed
    ev = yaml.safe_load(out.read_text())["evaluation"]
    assert set(ev["adaptive"]["decay_tau"]) <= {0.2, 0.8} and min(ev["adaptive"]["gain"]) > 0
    assert isinstance(load_monitor(out).evaluator.threshold, ActivityThreshold)
    assert main([*args, "--threshold", "activity", "--activity-inputs", "v"]) == 2
    assert "not an input" in capsys.readouterr().err
    assert main(args) == 0                      # the default stays fixed
    assert "adaptive" not in yaml.safe_load(out.read_text())["evaluation"]
