"""The satellite monitor's plausibility section: derived from design runs, holds what no
satellite can produce, and costs nothing on fault-free or faulty data it never saw.

Design seeds 1100-1102 (:mod:`satellite_fdi.validity`); scored here on seeds 1200-1203, used
nowhere else.
"""
import numpy as np

from fdi_monitor.monitor import load_monitor, monitor_from_config
from fdi_monitor.resources import config_path
from fdi_monitor.yamlsafe import safe_load_yaml
from satellite_fdi import robustness, validity
from satellite_fdi.study import simulate

SCORING_SEEDS = (1200, 1201, 1202)
FAULT_SEED = 1203
ONSET = 10.0                 # s, actuator fault on y
ABSURD_AT = 2.0              # s, one gyro-x sample of 1e200
SKIP = robustness.SKIP       # s, the warm start from one noisy sample


def _shipped():
    return safe_load_yaml(config_path("satellite_monitor.yaml"), "monitor file")


def _run(monitor, t, u, y):
    monitor.reset(u[0], y[0])
    return monitor.run_batch(t, u, y)


def test_shipped_section_is_what_the_design_runs_give():
    shipped = _shipped()["validity"]
    section, design = validity.validity_section()
    assert shipped["envelope"] is None and section["envelope"] is None
    assert shipped["plausibility"]["persist"] == section["plausibility"]["persist"]
    got, want = shipped["plausibility"]["channels"], section["plausibility"]["channels"]
    assert set(got) == {"T_ux", "T_uy", "T_uz", "x", "y", "z"} == set(want)
    for name in want:
        np.testing.assert_allclose(got[name]["range"], want[name]["range"], rtol=1e-12)
        np.testing.assert_allclose(got[name]["max_rate"], want[name]["max_rate"], rtol=1e-12)
    # every design fault run fits with the margin the rule asks for
    assert design["span_factor"] >= validity.MARGIN * design["span_factor_needed"]
    assert design["rate_factor"] >= validity.MARGIN * design["rate_factor_needed"]


def test_absurd_sample_is_held_and_a_later_actuator_fault_is_detected():
    sizes = robustness.mdf(config_path("satellite_monitor.yaml"))
    rec = robustness.simulate({"seed": FAULT_SEED, "duration": 20.0, "noise": robustness.NOISE,
                               "faults": {"y": {"type": "step", "amplitude": 5 * sizes[1],
                                                "start": ONSET, "end": 20.0}}})
    t, u, y = rec["t"], rec["u"], rec["y"].copy()
    k = int(np.searchsorted(t, ABSURD_AT))
    y[k, 0] = 1e200
    doc = _shipped()
    with_section = load_monitor(config_path("satellite_monitor.yaml"))
    without = monitor_from_config({key: v for key, v in doc.items() if key != "validity"},
                                  config_path("satellite_monitor.yaml").parent)

    b = _run(with_section, t, u, y)
    assert not b.plausible[k] and "1e+200" in b.implausible_detail[k], b.implausible_detail[k]
    assert b.plausible[:k].all() and b.plausible[k + 1:].all()
    for name in ("fault_estimate", "evaluation", "fault_signal"):
        assert np.isfinite(getattr(b, name)).all(), name
    before = (t >= SKIP) & (t < ONSET)
    assert not b.detected[before].any()
    after = np.flatnonzero((t >= ONSET) & b.detected[:, 1])
    assert after.size and t[after[0]] - ONSET < 2.0, after[:1]
    assert not b.detected[t >= ONSET][:, [0, 2]].any()     # isolated on y

    # control: without the section the observer takes the sample, and its fault estimate is
    # absurd (beyond 1e100 N·m) until the end of the run, the fault at 10 s included
    c = _run(without, t, u, y)
    assert (np.abs(c.fault_estimate[k + 1:]).max(axis=1) > 1e100).all()


def test_no_false_alarm_and_no_held_sample_on_held_out_runs():
    monitor = load_monitor(config_path("satellite_monitor.yaml"))
    for seed in SCORING_SEEDS:
        rec = simulate(60.0, robustness.NOISE, seed, faults=False)
        b = _run(monitor, rec.t, rec.u, rec.y)
        assert b.plausible.all(), (seed, [d for d in b.implausible_detail if d][:3])
        assert not b.detected.any(), (seed, b.detected.sum(axis=0))
    # conditions the design saw only on its own seed: ×5 gyro noise, and large faults
    sizes = robustness.mdf(config_path("satellite_monitor.yaml"))
    names = {"fault-free gyro noise x5", "steps all 5x", "lost actuator x"}
    for cond in (c for c in robustness.conditions(sizes, quick=True) if c["name"] in names):
        d = robustness.simulate(dict(cond, seed=SCORING_SEEDS[0]))
        b = _run(monitor, d["t"], d["u"], d["y"])
        assert b.plausible.all(), (cond["name"], [x for x in b.implausible_detail if x][:3])
    rec = simulate(120.0, robustness.NOISE, SCORING_SEEDS[1], faults=True)   # paper [SAT] eq. (31)
    assert _run(monitor, rec.t, rec.u, rec.y).plausible.all()
