"""The own-plant workflow end to end on the induction motor, through nodes and bags only
(``python -m dfim_fdi.im_proof --quick``): fault-free bags recorded by the ``recorder`` node
from the generic ``simulator`` node (separate processes, DDS on loopback) → identify bag →
design pi → calibrate → validate (section 6 faults injected) → the generic ``observer`` node
running the calibrated monitor from parameters only on the section 6 fault scenario, live.

Short bags (20 s) and two clusters keep it to about a minute on a quiet machine; the
full-size run and its figures are in docs/own_plant.md."""
import json

import numpy as np
import pytest
import yaml

from dfim_fdi import im_proof
from dfim_fdi.im_bags import INPUTS, OUTPUTS, check_bag
from fdi_monitor.bag import BagReader, read_columns
from fdi_monitor.cli import main
from fdi_monitor.workflow.calibrate import count_alarms, poisson_interval, thresholds_for_rate
from fdi_monitor.workflow.identify import WorkflowError, check_excitation
from fdi_monitor.workflow.records import align, parse_signal, read_record, signals_from_spec
from fdi_monitor.bag import TopicColumns
from fdi_monitor.workflow.validate import Injection, parse_injection


@pytest.fixture(scope="module")
def proof(tmp_path_factory):
    from fdi_monitor import runtime

    if runtime.backend() == "rclpy":
        # minutes of node processes per run on rclpy: the suite must stay under 20 min; the
        # rclpy nodes are covered by test_plant_registry, test_nodes_live and test_demo
        pytest.skip("the bag workflow end to end through the nodes runs in the DDS-backend pass")
    out = tmp_path_factory.mktemp("im_proof")
    assert im_proof.main(["--out", str(out), "--quick"]) == 0
    return out, json.loads((out / "summary.json").read_text())


@pytest.fixture(scope="module")
def bags(proof):
    out, _ = proof
    return [str(out / "bags" / name) for name in ("ident_11", "valid_12", "heldout_14")]


def test_pipeline_end_to_end_through_the_nodes(proof):
    out, s = proof
    plan = im_proof.QUICK
    # identify: the requested clusters, both models fit the validation bag
    rep = json.loads((out / "identify.json").read_text())
    assert rep["model"]["n_models"] == plan.clusters == s["identify"]["n_models"]
    assert rep["split"]["by"] == "bag" and rep["validation"]["bags"] == [str(out / "bags" / "valid_12")]
    for kind in ("one_step", "free_run"):
        for which in ("multimodel", "global"):
            assert all(0 < v < 0.2 for v in rep["nrmse"][kind][which].values())
    assert (out / "plots" / "identification_validation.png").stat().st_size > 10_000
    # calibrate: leave-one-bag-out over the calibration bags
    cal = json.loads((out / "im_monitor.json").read_text())
    folds = cal["cross_validation"]["folds"]
    assert len(folds) == len(plan.calib) == 2 and all(f["hours"] > 0 for f in folds)
    lo, hi = cal["cross_validation"]["achieved"]["ci95_per_hour"]
    assert lo <= cal["cross_validation"]["achieved"]["rate_per_hour"] <= hi
    doc = yaml.safe_load((out / "im_monitor.yaml").read_text())
    assert doc["channels"] == ["speed", "i_s"]
    # validate: the compressed section 6 scenario injected into the held-out bag
    v = json.loads((out / "validate.json").read_text())
    faults = v["per_bag"][0]["faults"]
    assert [f["channel"] for f in faults] == ["i_s", "speed"]
    assert [f["detected"] for f in faults] == [True, True] and all(f["isolated"] for f in faults)
    assert all(f["delay_s"] < f["end"] - f["start"] for f in faults)   # detected inside the window
    assert all(f["wrongly_isolated_fraction"] < 0.1 for f in faults)
    mdf = v["minimal_detectable_step"]
    assert 0 < mdf["speed"]["amplitude"] < 12 and 0 < mdf["i_s"]["amplitude"] < 0.6
    assert "controller" in v["limitation"]
    # live: the generic observer node on the simulator's fault scenario, scored from the bag
    live = s["live"]
    log = (out / "bags" / "logs" / "live.observer.log").read_text()[-1500:]
    # an output for every sample (reliable keep-all end to end)
    assert live["samples"] == live["outputs"] == round(plan.duration / 2e-3), (live, log)
    for ch in ("speed", "i_s"):
        m = live["channels"][ch]
        assert m["fault_windows"] == 1 and m["missed_detections"] == 0 and m["false_alarms"] == 0
        assert m["isolation_accuracy"] > 0.9                  # Table 3: only its own residual fires
        # open loop: the live run and the offline injection into the same realisation agree
        assert m["detection_delay_s"] == pytest.approx(live["offline_same_seed"][ch]["delay_s"], abs=2.5e-3)


def test_observer_ran_from_parameters_only(proof):
    out, s = proof
    obs = s["live"]["observer_parameters"]
    # everything the node needs comes from the monitor file's recorded signal mapping
    assert obs["measurement_topic"] == "/im/measurement" and obs["measurement_fields"] == ["vector.x", "vector.y"]
    assert obs["input_topic"] == "/im/input" and obs["input_fields"] == ["vector.x"]
    assert obs["measurement_units"] == ["rad/s", "A"] and obs["input_units"] == ["Hz"]
    log = (out / "bags" / "logs" / "live.observer.log").read_text()
    assert "observer: backend" in log and "samples received" in log
    cmd = im_proof.observer_command_line(obs)
    assert cmd.startswith("observer --ros-args -p monitor_file:=") and "plant_module" not in cmd
    n = round(im_proof.QUICK.duration / 2e-3)
    for topic in ("/im/observer/fault_estimate", "/im/observer/evaluation", "/im/measurement"):
        stamps = read_columns(out / "live_bag", topic, ["vector.x"]).stamp_ns
        missing = np.setdiff1d(np.arange(n) * 2_000_000, stamps)
        assert missing.size == 0 and np.unique(stamps).size == n, (topic, missing[:5] * 1e-9, missing.size)
    assert BagReader(out / "live_bag").topics["/diagnostics"].message_count > 0


def test_bags_recorded_through_the_nodes_are_the_simulation(proof):
    out, _ = proof
    from dfim_fdi.induction_motor import ImSimulator

    rec = read_record(out / "bags" / "ident_11", signals_from_spec(INPUTS), signals_from_spec(OUTPUTS))
    run = ImSimulator(seed=11).run(im_proof.QUICK.duration)
    assert rec.sample_time == pytest.approx(0.002) and rec.notes["gaps"] == 0
    assert np.array_equal(rec.y, run.y) and np.array_equal(rec.u, run.u)   # nothing lost or changed on the way
    topics = BagReader(out / "bags" / "ident_11").topics
    assert set(topics) == {"/im/measurement", "/im/input", "/im/truth/output", "/im/truth/fault"}
    assert set(check_bag(out / "bags" / "ident_11", len(run))) == set(topics)   # every stamp on every topic
    assert "recorded" in (out / "bags" / "logs" / "ident_11.recorder.log").read_text()
    with pytest.raises(RuntimeError, match="distinct stamps"):
        check_bag(out / "bags" / "ident_11", len(run) + 1)


def test_clear_errors(bags, tmp_path, capsys):
    base = ["identify", "bag", bags[0], "--out", str(tmp_path / "m.yaml"), "--report", str(tmp_path / "r.json")]
    assert main(base + ["--inputs", "/im/missing.vector.x", "--outputs", OUTPUTS[0]]) == 2
    err = capsys.readouterr().err
    assert "no topic" in err and "/im/missing" in err
    assert main(base + ["--inputs", "/im/input.header.frame_id", "--outputs", OUTPUTS[0]]) == 2
    assert "is not numeric" in capsys.readouterr().err
    assert main(base + ["--inputs", "/im/input.vector.z", "--outputs", OUTPUTS[0]]) == 2
    assert "too little excitation: input /im/input.vector.z is constant" in capsys.readouterr().err
    assert main(base + ["--inputs", INPUTS[0], "--outputs", OUTPUTS[0], "--skip", "20000"]) == 2
    assert "too little data" in capsys.readouterr().err


def test_alignment_hold_and_interpolation():
    sig_u, sig_y = parse_signal("/u.vector.x"), parse_signal("/y.vector.x")
    ns = 1_000_000
    ys = np.arange(0, 20) * 2 * ns               # outputs every 2 ms
    us = np.arange(0, 10) * 4 * ns + ns          # inputs every 4 ms, offset 1 ms
    y = TopicColumns("/y", "t", ("v",), ys, ys, (ys / ns)[:, None].astype(float))
    u = TopicColumns("/u", "t", ("v",), us, us, np.arange(10.0)[:, None])
    r = align("b", [(sig_u, u)], [(sig_y, y)])
    # base = output stamps from the first input on (1 ms) to the last input (37 ms): 2, 4, ..., 36
    assert np.allclose(r.t, np.arange(0, 18) * 0.002)
    assert np.allclose(r.u[:, 0], ((np.arange(2, 37, 2) - 1) // 4))     # zero-order hold
    assert r.notes["resampled"] == {"/u.vector.x": "zero-order hold"}
    y2 = TopicColumns("/y2", "t", ("v",), us, us, (us / ns)[:, None].astype(float))
    r2 = align("b", [(sig_u, u)], [(sig_y, y), (parse_signal("/y2.vector.x"), y2)])
    assert np.allclose(r2.y[:, 1], r2.y[:, 0])                             # linear in time: exact


def test_excitation_check_and_signal_parsing():
    rng = np.random.default_rng(0)
    y = rng.standard_normal((2000, 1))
    square = np.repeat([0.0, 1.0] * 10, 100)[:, None]
    check_excitation(np.repeat(rng.uniform(size=200), 10)[:, None], y, ["u"], ["y"], 4)
    with pytest.raises(WorkflowError, match="constant"):
        check_excitation(np.ones((2000, 1)), y, ["u"], ["y"], 4)
    with pytest.raises(WorkflowError, match="not persistently exciting"):
        check_excitation(np.sin(np.arange(2000) * 0.3)[:, None], y, ["u"], ["y"], 4)
    check_excitation(square, y, ["u"], ["y"], 1)
    with pytest.raises(ValueError, match="TOPIC.FIELD"):
        parse_signal("/nodot")
    s = signals_from_spec([{"topic": "/a", "field": "vector.y", "name": "i", "unit": "A"}])[0]
    assert (s.topic, s.field, s.label, s.unit) == ("/a", "vector.y", "i", "A")
    assert parse_injection("speed:ramp:0.5:1:3") == Injection("speed", "ramp", 0.5, 1.0, 3.0)
    with pytest.raises(ValueError, match="kind"):
        parse_injection("speed:square:1")


def test_threshold_for_rate_extrapolates_and_counts():
    rng = np.random.default_rng(1)
    ts = 0.01
    stats = [np.abs(rng.standard_normal((36_000, 2))) for _ in range(4)]   # 4 × 6 min
    h_hi, _ = thresholds_for_rate(stats, ts, 10.0)
    h_lo, _ = thresholds_for_rate(stats, ts, 0.1)
    assert np.all(h_lo > h_hi)                    # a lower rate needs higher thresholds
    total, per = count_alarms(np.array([[0, 0], [2, 0], [0, 0], [2, 2], [2, 0]], float), np.array([1.0, 1.0]))
    assert total == 2 and per.tolist() == [2, 1]
    lo, hi = poisson_interval(0, 1.0)
    assert lo == 0 and 3.6 < hi < 3.8              # exact 95 % upper bound for 0 events: 3.69
    with pytest.raises(WorkflowError, match="far"):
        thresholds_for_rate(stats, ts, 0.0)


def test_config_file_and_time_split(bags, tmp_path):
    cfg = {"bags": [bags[0]], "inputs": list(INPUTS),
           "outputs": [{"topic": "/im/measurement", "field": "vector.x", "name": "speed", "unit": "rad/s"},
                       {"topic": "/im/measurement", "field": "vector.y", "name": "i_s", "unit": "A"}],
           "validation_fraction": 0.25, "out": str(tmp_path / "m.yaml"), "report": str(tmp_path / "r.json"),
           "options": {"radius": 0.6, "coupling": "none", "skip": 500}}
    (tmp_path / "cfg.yaml").write_text(yaml.safe_dump(cfg))
    assert main(["identify", "bag", "--config", str(tmp_path / "cfg.yaml")]) == 0
    rep = json.loads((tmp_path / "r.json").read_text())
    assert rep["split"] == {"by": "time", "fraction": 0.25, "cut_s": pytest.approx(15.0)}
    assert rep["validation"]["samples"] == 2500 and rep["identification"]["samples"] == 7500
    assert [o["name"] for o in rep["outputs"]] == ["speed", "i_s"]
