"""Seed-000 reproduction end to end on short runs (``--quick``): the command writes every table
as valid JSON and every figure as PNG, and the monitor file it writes loads and reproduces
the study's detections and reported fault estimate on a fresh simulated record; the choice of
the reported estimate's low pass on synthetic design runs."""
import json

import numpy as np
import pytest

from fdi_monitor import cli
from fdi_monitor.resources import config_path


@pytest.fixture(scope="module")
def quick_dir(tmp_path_factory):
    config_path("dfim_multimodel.yaml")    # shipped: a missing file fails here, naming it
    out = tmp_path_factory.mktemp("seed000")
    rc = cli.main(["reproduce", "seed000", "--out", str(out), "--quick", "--processes", "2"])
    assert rc == 0
    return out


def test_tables_and_figures_are_written(quick_dir):
    for name in ("summary.json", "dfim_headline.json", "dfim_variants.json", "dfim_runs.json",
                 "dfim_minimal_detectable.json", "dfim_validities.json", "dfim_load_bound.json"):
        data = json.loads((quick_dir / name).read_text())
        assert data, name
    head = json.loads((quick_dir / "dfim_headline.json").read_text())
    for label in ("b11_baseline", "chosen"):
        h = head[label]
        assert len(h["delay_max_s"]) == 3 and len(h["thresholds"]) == 3
        assert all(t > 0 for t in h["thresholds"])
        assert h["heldout_false_alarm_episodes"] >= 0
    # the i_rq sinusoid of docs/method.md §4.8 (10 A) is detected even on short runs
    assert head["b11_baseline"]["delay_max_s"][2] is not None
    pngs = sorted(quick_dir.glob("*.png"))
    assert len(pngs) >= 5
    for p in pngs:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_written_monitor_file_reproduces_the_study(quick_dir):
    from dfim_fdi import monitor_design as md
    from fdi_monitor.monitor import load_monitor

    mon = load_monitor(quick_dir / "dfim_monitor.yaml")
    assert mon.channels == md.CHANNELS
    run = md.simulate({"seed": 777, "duration": 10.0, "faults": md.sinusoid_faults(on=(False, False, True))})
    mon.reset(run["u"][0], run["y"][0])
    b = mon.run_batch(run["t"], run["u"], run["y"])
    # the same evaluation through the study's own path gives identical detections
    import yaml

    doc = yaml.safe_load((quick_dir / "dfim_monitor.yaml").read_text())
    ev_cfg = {k: v for k, v in doc["evaluation"].items() if k != "source"}
    ref = md.evaluate(ev_cfg, b.fault_signal, run["u"], mon.sample_time)
    assert np.array_equal(ref["detected"], b.detected)
    assert np.array_equal(ref["isolated"], b.isolated)
    # the i_rq fault is flagged after its onset, and with the diagonal signature (Table 3) a
    # channel is isolated exactly when it is detected
    assert b.detected[run["t"] >= 5.0, 2].any()
    assert np.array_equal(b.isolated, b.detected)
    # the reported fault estimate is the study's choice of low pass on the raw M f̂
    from fdi_monitor.evaluation import FaultEstimateFilter

    head = json.loads((quick_dir / "dfim_headline.json").read_text())
    tau = head["chosen"]["estimate_lowpass_tau"]
    assert doc["estimate"]["lowpass_tau"] == tau and all(x in md.ESTIMATE_TAU_GRID for x in tau)
    assert np.array_equal(b.fault_estimate, FaultEstimateFilter(3, mon.sample_time, tau).batch(b.fault_signal))
    assert all(v is not None and v > 0 for v in head["chosen"]["fault_nrmse_reported_single"])


def test_reproduce_command_errors_cleanly(tmp_path, capsys):
    rc = cli.main(["reproduce", "seed000", "--out", str(tmp_path), "--model", str(tmp_path / "nope.yaml")])
    assert rc == 2
    assert "nope.yaml" in capsys.readouterr().err


def test_shipped_dfim_monitor_is_current_and_works():
    """config/dfim_monitor.yaml: calibrated for the shipped model (digest), no alarm on a fresh
    fault-free record, and the docs/method.md §4.8 i_rq fault detected and isolated within 0.5 s."""
    import hashlib

    import yaml

    from dfim_fdi import monitor_design as md
    from fdi_monitor.monitor import load_monitor

    path = config_path("dfim_monitor.yaml")
    doc = yaml.safe_load(path.read_text())
    if isinstance(doc["observer"]["model"], str):
        model = path.parent / doc["observer"]["model"]
        assert hashlib.sha256(model.read_bytes()).hexdigest() == doc["provenance"]["model_sha256"], \
            "the shipped model changed since the monitor was calibrated: rerun the monitor design"
    mon = load_monitor(path)
    for faults, seed in ((None, 901), (md.sinusoid_faults(on=(False, False, True)), 902)):
        run = md.simulate({"seed": seed, "duration": 20.0, "faults": faults})
        mon.reset(run["u"][0], run["y"][0])
        b = mon.run_batch(run["t"], run["u"], run["y"])
        after_warmup = run["t"] >= 1.0
        if faults is None:
            assert not b.detected[after_warmup].any()
        else:
            from fdi_monitor import metrics

            assert not b.detected[after_warmup & (run["t"] < 5.0)].any()
            assert metrics.detection_delay(run["t"], b.isolated[:, 2], 5.0) < 0.5
            assert not b.isolated[:, :2].any()
            # the reported (low-passed) estimate is at least as accurate as the raw M f̂
            assert mon.estimate is not None
            raw = md.estimate_nrmse(run["faults"], b.fault_signal, run["t"], 2)
            reported = md.estimate_nrmse(run["faults"], b.fault_estimate, run["t"], 2)
            assert reported <= raw


def test_choose_estimate_tau_uses_design_runs_and_trades_lag_against_noise():
    """Synthetic design runs: channel 0 noisy, channel 2 clean; the chosen low pass is longer
    where the raw estimate is noisier, runs that are not docs/method.md §4.8 single faults are ignored, and a
    channel without a design run is an error."""
    from dfim_fdi import monitor_design as md

    rng = np.random.default_rng(3)
    ts = 1e-3
    t = np.arange(0, 30.0, ts)
    runs, signals = [], []
    for j, noise in ((0, 2.0), (1, 0.3), (2, 0.0)):
        f = np.zeros((t.size, 3))
        f[:, j] = np.where(t >= 5.0, md.B10_AMPLITUDES[j] * np.sin(2 * np.pi * md.B10_FREQUENCIES[j] * (t - 5.0)), 0.0)
        runs.append({"name": f"b10_{md.CHANNELS[j]}", "t": t, "faults": f})
        signals.append(f + noise * rng.normal(size=f.shape))
    # a run the choice must ignore (not a single-fault design run): it would pull channel 2 to τ > 0
    runs.append({"name": "experimental", "t": t, "faults": runs[2]["faults"]})
    signals.append(runs[2]["faults"] + 5.0 * rng.normal(size=(t.size, 3)))
    info = {}
    tau = md.choose_estimate_tau(runs, signals, ts, info=info)
    assert tau[2] == 0.0                      # noise-free: any filter only adds lag
    assert tau[0] > tau[1] > 0.0              # noisier → longer low pass
    assert info["lowpass_tau"] == tau and set(info["design_nrmse_mean"]) == {str(g) for g in md.ESTIMATE_TAU_GRID}
    best = info["design_nrmse_mean"][str(tau[0])][0]
    assert all(v[0] >= best for v in info["design_nrmse_mean"].values())
    with pytest.raises(ValueError, match="i_rq"):
        md.choose_estimate_tau(runs[:2], signals[:2], ts)
