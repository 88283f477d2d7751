"""dfim_fdi.estimate_study on synthetic records: the edge SNR and the bounds measure what they
say (a known jump over a known noise; an estimate told the edges), and the choice is made on
the records it is given."""
import math

import numpy as np
import pytest

from dfim_fdi import estimate_study as es
from dfim_fdi import robustness as rb

TS = 1e-3


def _records(rng):
    K = 20000
    t = np.arange(K) * TS
    runs, obs = [], []
    specs = [("fault-free", "fault_free", 0, 0.0)]
    for j, ch in enumerate(rb.CHANNELS):
        specs += [(f"step {ch} 5x", "step", j, 5 * rb.MDF[j]), (f"pulses {ch} 5x", "pulses", j, 5 * rb.MDF[j])]
    for name, kind, j, amp in specs:
        f = np.zeros((K, 3))
        if kind == "step":
            f[(t >= rb.ONSET) & (t < rb.FAULT_END), j] = amp
        elif kind == "pulses":
            f[(t >= rb.ONSET) & (t < rb.FAULT_END) & (np.mod(t - rb.ONSET, 2.0) < 0.5), j] = amp
        noise = rng.normal(size=(K, 3)) * [0.5, 0.1, 0.1]
        r = f + noise
        det = np.zeros((K, 3), dtype=bool)
        det[(t >= rb.ONSET + 0.1) & (t < rb.FAULT_END), j] = kind != "fault_free"
        u = np.zeros((K, 1))
        u[::5000] = 1.0                 # input jumps: the detector blanks the samples after them
        runs.append({"t": t, "u": u, "faults": f, "cond": {"name": name, "kind": kind}, "seed": 0})
        innovation = np.vstack([np.zeros((1, 3)), np.diff(r, axis=0)])     # one-step: the jump, once
        obs.append({"residual": r, "innovation": innovation, "fault_signal": r, "detected": det,
                    "estimate": r, "level": 2 * det})
    return runs, obs


def test_edge_snr_and_oracle_bounds_on_a_known_jump():
    runs, obs = _records(np.random.default_rng(1))
    snr = es.edge_snr(runs, obs)
    # white noise σ: std of r is σ, of Δr √2 σ; the jump is 1.1 A
    assert abs(snr["std_residual"][1] - 0.1) < 0.005 and abs(snr["std_diff_residual"][1] - 0.1 * math.sqrt(2)) < 0.005
    assert abs(snr["edge_jump_diff_residual"][1] - 1.1) < 0.3
    assert abs(snr["snr_innovation"][1] - 1.1 / (0.1 * math.sqrt(2))) < 2.0
    bounds = es.oracle_bounds(runs, obs)
    # white noise: the segment mean since the true edge is nearly exact, one sample is σ/1.1 off
    assert bounds["step i_rd 5x"]["segment_mean"] < 0.02
    assert 0.05 < bounds["step i_rd 5x"]["edge_jump_innovation"] < 0.3
    assert bounds["step i_rd 5x"]["shipped"] > 0.05         # the raw residual as "estimate"


def test_choose_returns_a_section_the_monitor_accepts():
    from fdi_monitor.evaluation.estimate import estimate_from_config

    runs, obs = _records(np.random.default_rng(2))
    keep = [k for k, r in enumerate(runs) if r["cond"]["kind"] != "pulses"]     # steps: where it must win
    runs, obs = [runs[k] for k in keep], [obs[k] for k in keep]
    grid = dict(es.GRID, lookback=(0.3,), blend=(0.05,), line_min=(2.0,), track_tau=(0.2,),
                track_threshold_5x=(1.0, math.inf))
    out = es.choose(runs, obs, grid, log=lambda *_: None)
    est = estimate_from_config(out["estimate"], 3, TS)
    assert est.to_config()["kind"] == "jump"
    for row in out["table"]:      # the raw residual as the "shipped" estimate is worse on steps
        assert row["objective"] < row["shipped_objective"]
    import pytest

    with pytest.raises(ValueError, match="channel speed"):
        es.choose([r for r in runs if "speed" not in r["cond"]["name"]],
                  [o for r, o in zip(runs, obs) if "speed" not in r["cond"]["name"]], grid, log=lambda *_: None)


def test_choose_with_a_fixed_segment_model_chooses_only_the_fallback():
    runs, obs = _records(np.random.default_rng(4))
    grid = dict(es.GRID, fallback_window=(0.3,), fallback_threshold_5x=(1.0, math.inf), fallback_latch=(True,))
    out = es.choose(runs, obs, grid, log=lambda *_: None, fixed=es.JUMP_WITHOUT_FALLBACK)["estimate"]
    for key in ("lookback", "line_threshold", "line_min", "track_threshold"):
        assert out[key] == pytest.approx(es.JUMP_WITHOUT_FALLBACK[key])
    assert out["fallback_tau"] == es.BASELINE["lowpass_tau"] and out["fallback_window"] == [0.3] * 3
    assert out["fallback_latch"] is True
    assert all(h == math.inf or h == pytest.approx(5 * m) for h, m in zip(out["fallback_threshold"], rb.MDF))


def test_study_conditions_add_pulses_and_sinusoids_and_the_seed_sets_never_meet():
    names = [c["name"] for c in es.study_conditions()]
    for ch in rb.CHANNELS:
        assert {f"pulses {ch} 1x", f"pulses {ch} 2x", f"pulses {ch} 5x", f"step {ch} 5x", f"sinusoid {ch}"} <= set(names)
    assert not set(es.DESIGN_SEEDS) & set(es.SCORING_SEEDS)


def test_innovation_detector_finds_clean_jumps_and_counts_false_edges():
    runs, obs = _records(np.random.default_rng(3))
    det = es.innovation_detector(runs, obs, channel=1, h=5.0)
    # white noise of σ √2 in e: a 5σ outlier is rare; a 5× jump of 1.1 A (7.8σ) is found at once
    assert det["false_edges"] <= 1 and det["false_edges_without_blanking"] >= det["false_edges"]
    assert det["nrmse"]["step i_rd 5x"] < 0.3          # one sample of σ √2 = 0.14 A on 1.1 A; missed: 1.0
