"""Scoring of the field-robustness benchmark on hand-made records, and the satellite's
lost-actuator simulation.

``score_run`` must count exactly the ERROR episodes, cross flags and delays a hand-made record
contains; the lost-actuator record's true fault must be the applied minus the commanded torque
on the lost axis only.
"""
import numpy as np
import pytest

from dfim_fdi import robustness as rb

TS = 1e-3


def _record():
    t = np.arange(20000) * TS
    faults = np.zeros((t.size, 3))
    faults[(t >= 4.0) & (t < 10.0), 1] = 0.5
    det = np.zeros((t.size, 3), dtype=bool)
    det[(t >= 4.2) & (t < 6.0), 1] = True        # two ERROR episodes on the faulted channel
    det[(t >= 6.5) & (t < 11.0), 1] = True
    det[(t >= 5.0) & (t < 5.1), 2] = True        # a cross flag
    det[(t >= 15.0) & (t < 15.5), 0] = True      # a false alarm outside faults
    raw = det.copy()
    raw[(t >= 7.0) & (t < 7.2), 1] = False       # the raw flag has one more episode
    level = det.astype(np.int8) * 2
    level[(t >= 17.0) & (t < 18.0), 2] = 1       # 1 s of WARN outside faults
    est = faults + 0.05
    out = {"detected": det, "raw": raw, "level": level, "episodes": np.zeros((t.size, 3), int),
           "duty": np.ones((t.size, 3)), "estimate": est, "fault_signal": est}
    return {"t": t, "faults": faults, "seed": 0}, out


def test_score_run_counts_what_the_record_contains():
    run, out = _record()
    cond = {"name": "step i_rd", "kind": "step"}
    s = rb.score_run(cond, run, out, hold_s=1.0)
    assert s["channels"] == ["i_rd"]
    assert s["delay_s"] == [pytest.approx(0.2)]
    assert s["error_episodes_per_fault"] == [2] and s["raw_episodes_per_fault"] == [3]
    assert s["cross_flags"] == 1
    assert s["error_episodes_outside"] == 1
    # outside = after 1 s skip, away from [4, 10 + 2 + 1] s: 1..4 s and 13..20 s = 10 s
    assert abs(s["minutes_outside"] - 10.0 / 60.0) < 1e-3
    assert abs(s["error_episodes_per_10min"] - 60.0) < 0.1
    assert abs(s["warn_s_per_10min"] - 60.0) < 0.1
    assert abs(s["estimate_nrmse"][0] - 0.1) < 1e-9
    summ = rb.summarise([s])
    assert summ[0]["error_episodes_per_fault_max"] == 2 and summ[0]["missed"] == 0
    assert "step i_rd" in rb.format_table(summ)


def test_lost_actuator_fault_is_applied_minus_commanded():
    from satellite_fdi import robustness as sr

    job = {"seed": 5, "duration": 14.0, "faults": {}, "noise": sr.NOISE, "lost": "y"}
    rec = sr.simulate(job)
    t = rec["t"]
    assert np.all(rec["faults"][t < sr.ONSET] == 0) and np.all(rec["faults"][:, [0, 2]] == 0)
    late = t >= sr.ONSET
    # the lost axis delivers nothing: the fault cancels the command exactly
    np.testing.assert_allclose(rec["faults"][late, 1], -rec["u"][late, 1], rtol=0, atol=1e-15)


def test_load_transient_design_finds_the_speed_dip_at_a_load_step_and_the_section_removes_it():
    """Design seed 2038 at 0/3 N·m has a speed false alarm 0.04 s after a load step (34.04 s):
    the design gates the speed channel with the sign the records show, and the rule with that
    section has no ERROR episode left on those records, the rule without it one at least."""
    from fdi_monitor.resources import config_path

    res = rb.design_load_transient(config_path("dfim_monitor.yaml"), (2038,), duration=36.0, processes=1,
                                   log=lambda m: None)
    tr = res["transient"]
    assert tr is not None and tr["sign"] == [-1.0, 0.0, 0.0]
    assert 0 < tr["min_step"] and tr["bound"] >= 1.0
    table = {row["rule"]: row["error_episodes"] for row in res["table"]}
    assert table["shipped without transient"]["load 0/3 N·m"] >= 1
    assert sum(table["with transient"].values()) == 0
