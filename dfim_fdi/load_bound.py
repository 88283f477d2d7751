"""How early can *any* i_rd test see an i_rd sensor fault under the unmeasured load torque?

docs/method.md §4.9 ("Detectability floor for i_rd"): a slow i_rd sensor offset cannot be told apart
from load torque (≈ 0.535 A per N·m), and with the 0/2 N·m PRBS load the floor is about 1 A.
The target of docs/seed000.md is to detect the default i_rd fault of docs/method.md §4.8
 (5 A, 0.04 Hz sinusoid) within 1.0 s of
onset (max over the fault realisations of ``monitor_design.FAULT_SEEDS``).  This module
measures how much of that second the load alone takes away, independently of any
identified model, observer or gain:

* **Analytic bound.**  A test that reads the i_rd channel only (Table 3 isolation) sees
  ``r = f + b_d (L − L_ref) + noise``.  With the load anywhere in ``[L_min, L_max]`` the
  fault-free ``r`` spans ``±s`` with ``s = |b_d| (L_max − L_min) / 2`` around ``L_ref`` (the
  mid value); a fault ``f`` under the adversarial load is indistinguishable from a fault-free
  record at the other extreme while ``f ≤ 2 s``.  For ``f = A sin(2π F (t − onset))`` no
  zero-false-alarm test can fire before ``d* = asin(2 s / A) / (2π F)``.
* **Oracle.**  A test that knows the closed-loop plant *exactly* except the load, taken as the
  constant ``L_ref``: its residual is ``o = y_meas,i_rd − y_true,i_rd(L ≡ L_ref)``, the second
  term simulated with the same speed reference (the excitation draws reference, load and
  noise from separate seeded streams, so overriding the load leaves the rest unchanged).
  Evaluated like the shipped monitor — first-order low pass ``τ``, threshold ``factor ×`` the
  fault-free maximum of ``|LP_τ(o)|`` over the calibration seeds — and scored on the same
  fault seeds, with the held-out seeds counting false alarms.  A control run with the load
  held at ``L_ref`` in every record shows that the floor is the load's.
* **Load sensitivities** (least squares of the 0.2 s low-passed fault-free true outputs on
  ``[1, load, f_r]``): the price of removing the load through another channel.  The only
  other load-sensitive output is i_rq; cancelling the load from i_rd through it scales every
  i_rq sensor fault by ``|b_d / b_q|`` into the i_rd test, which then flags i_rd under i_rq
  faults (Table 3 isolation breaks; docs/seed000.md, "load-decoupled i_rd").

Command line: ``python -m dfim_fdi.load_bound [--out FILE.json] [--quick]``; the seed-000
reproduction writes the same study to ``dfim_load_bound.json``.
"""
from __future__ import annotations

import argparse
import json
import math
from typing import Any, Sequence

import numpy as np

from dfim_fdi import monitor_design as md
from fdi_monitor.plaindata import json_safe

# the first-order low pass the monitor design uses for its signed pre-filter
_lowpass = md._signed_prefilter

__all__ = ["analytic_delay_bound", "load_sensitivities", "oracle_residual", "load_bound_study", "best_row", "main"]

I_RD = 1          # output index of i_rd (speed, i_rd, i_rq)
TAUS = (0.0, 0.02, 0.05, 0.1, 0.2)
FACTORS = (1.0, 1.1, 1.2)


def analytic_delay_bound(swing: float, amplitude: float, frequency_hz: float) -> float:
    """Earliest zero-false-alarm detection time (s after onset) of ``A sin(2π F t)`` against
    a nuisance that shifts the signal anywhere in ``±swing``: ``asin(2 swing / A) / (2π F)``
    (``inf`` when ``2 swing ≥ A``: the fault never leaves the nuisance band for sure)."""
    for name, v in (("swing", swing), ("amplitude", amplitude), ("frequency_hz", frequency_hz)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise ValueError(f"`{name}` = {v!r}: expected a finite number > 0")
    ratio = 2.0 * swing / amplitude
    return math.inf if ratio >= 1.0 else math.asin(ratio) / (2.0 * math.pi * frequency_hz)


def load_sensitivities(runs: Sequence[dict], sample_time: float, skip: float = 2.0,
                       tau: float = 0.2) -> dict[str, Any]:
    """Least-squares sensitivity of each true output to the load (per N·m) and to f_r, on the
    ``tau``-low-passed fault-free records after ``skip`` s."""
    if not runs:
        raise ValueError("`runs`: expected at least one fault-free record")
    n0 = int(round(skip / sample_time))
    Y = np.concatenate([_lowpass(r["y_true"], sample_time, tau)[n0:] for r in runs])
    L = np.concatenate([_lowpass(r["load_torque"], sample_time, tau)[n0:] for r in runs])
    U = np.concatenate([_lowpass(r["u"].reshape(-1), sample_time, tau)[n0:] for r in runs])
    X = np.column_stack([np.ones_like(L), L, U])
    coef, *_ = np.linalg.lstsq(X, Y, rcond=None)
    per_load = coef[1]
    return {"per_load": {c: float(v) for c, v in zip(md.CHANNELS, per_load)},
            "per_f_r": {c: float(v) for c, v in zip(md.CHANNELS, coef[2])},
            "i_rd_over_i_rq": float(abs(per_load[1] / per_load[2])) if per_load[2] != 0 else math.inf,
            "lowpass_tau_s": tau}


def oracle_residual(measured: dict, reference: dict, channel: int = I_RD) -> np.ndarray:
    """``y_meas − y_true`` of the reference record (same seed, load ≡ L_ref, no fault)."""
    if measured["y"].shape != reference["y_true"].shape:
        raise ValueError(f"records differ in length: {measured['y'].shape} vs {reference['y_true'].shape}")
    return measured["y"][:, channel] - reference["y_true"][:, channel]


def _oracle_table(cal, held, faults, sample_time: float, onset: float, skip: float) -> list[dict]:
    rows = []
    for tau in TAUS:
        def peak(pairs):
            out = []
            for meas, ref in pairs:
                o = _lowpass(oracle_residual(meas, ref), sample_time, tau)
                out.append(float(np.abs(o[meas["t"] >= skip]).max()))
            return out
        cal_max = max(peak(cal))
        held_peaks = peak(held)
        sig = [(_lowpass(oracle_residual(m, r), sample_time, tau), m["t"]) for m, r in faults]
        for factor in FACTORS:
            thr = factor * cal_max
            delays = []
            for o, t in sig:
                hit = np.flatnonzero((np.abs(o) > thr) & (t >= onset))
                delays.append(float(t[hit[0]] - onset) if hit.size else None)
            finite = [d for d in delays if d is not None]
            rows.append({"lowpass_tau_s": tau, "factor": factor, "threshold_A": thr,
                         "calibration_max_A": cal_max,
                         "heldout_alarmed_runs": int(sum(p > thr for p in held_peaks)),
                         "heldout_runs": len(held_peaks),
                         "delay_s": delays,
                         "delay_max_s": max(finite) if len(finite) == len(delays) else None})
    return rows


def load_bound_study(quick: bool = False, processes: int | None = None, l_ref: float | None = None,
                     amplitude: float | None = None, frequency_hz: float | None = None) -> dict[str, Any]:
    """The analytic bound, the oracle (PRBS load and constant-load control) and the load
    sensitivities on the seed-000 protocol (``quick``: short records, fewer seeds — a smoke
    test whose numbers mean nothing)."""
    from dfim_fdi.plant import SCENARIOS

    load_spec = SCENARIOS[md.SCENARIO].load
    if load_spec.kind != "prbs9":
        raise ValueError(f"scenario {md.SCENARIO!r}: load is {load_spec.kind!r}, expected 'prbs9'")
    l_min, l_max = float(load_spec.offset), float(load_spec.offset + load_spec.amplitude)
    l_ref = 0.5 * (l_min + l_max) if l_ref is None else float(l_ref)
    amplitude = md.B10_AMPLITUDES[I_RD] if amplitude is None else float(amplitude)
    frequency_hz = md.B10_FREQUENCIES[I_RD] if frequency_hz is None else float(frequency_hz)
    run_s, fault_s = (20.0, 8.0) if quick else (md.RUN_DURATION, 12.0)
    calib = md.CALIB_SEEDS[:2] if quick else md.CALIB_SEEDS
    heldout = md.HELDOUT_SEEDS[:1] if quick else md.HELDOUT_SEEDS
    fseeds = md.FAULT_SEEDS[-1:] if quick else md.FAULT_SEEDS
    fault = md.sinusoid_faults(on=tuple(j == I_RD for j in range(3)))

    jobs: list[dict] = []
    for load in (None, l_ref):          # measured under the PRBS load / the control with load ≡ L_ref
        jobs += [{"seed": s, "duration": run_s, "load": load} for s in calib + heldout]
        jobs += [{"seed": s, "duration": fault_s, "load": load, "faults": fault} for s in fseeds]
    jobs += [{"seed": s, "duration": run_s, "load": l_ref} for s in calib + heldout]   # oracle references
    jobs += [{"seed": s, "duration": fault_s, "load": l_ref} for s in fseeds]
    runs = md.simulate_many(jobs, processes)
    n = len(calib) + len(heldout) + len(fseeds)
    prbs, const, ref = runs[:n], runs[n:2 * n], runs[2 * n:]
    ts = float(prbs[0]["t"][1] - prbs[0]["t"][0])
    nc, nh = len(calib), len(heldout)

    def split(measured):
        pairs = list(zip(measured, ref))
        return pairs[:nc], pairs[nc:nc + nh], pairs[nc + nh:]

    sens = load_sensitivities(prbs[:nc], ts)
    swing = abs(sens["per_load"]["i_rd"]) * (l_max - l_min) / 2.0
    return {
        "protocol": {"calibration_seeds": list(calib), "heldout_seeds": list(heldout), "fault_seeds": list(fseeds),
                     "run_duration_s": run_s, "fault_duration_s": fault_s, "onset_s": md.ONSET,
                     "fault": {"channel": "i_rd", "amplitude_A": amplitude, "frequency_hz": frequency_hz},
                     "load_range_Nm": [l_min, l_max], "load_reference_Nm": l_ref, "quick": quick},
        "load_sensitivity": sens,
        "analytic": {"swing_A": swing, "delay_bound_s": analytic_delay_bound(swing, amplitude, frequency_hz)},
        "oracle_prbs_load": _oracle_table(*split(prbs), ts, md.ONSET, 1.0),
        "oracle_constant_load_control": _oracle_table(*split(const), ts, md.ONSET, 1.0),
    }


def best_row(rows: Sequence[dict], target_factor: float) -> dict | None:
    """The row with the smallest max delay among those with ``factor == target_factor`` and
    no held-out false alarm."""
    ok = [r for r in rows if r["factor"] == target_factor and r["heldout_alarmed_runs"] == 0
          and r["delay_max_s"] is not None]
    return min(ok, key=lambda r: r["delay_max_s"]) if ok else None


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m dfim_fdi.load_bound", description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=None, help="write the study as JSON here")
    ap.add_argument("--quick", action="store_true", help="short records (smoke test; numbers mean nothing)")
    ap.add_argument("--processes", type=int, default=None)
    a = ap.parse_args(argv)
    res = load_bound_study(quick=a.quick, processes=a.processes)
    s = res["load_sensitivity"]
    print(f"load sensitivity (A/N·m): i_rd {s['per_load']['i_rd']:.3f}, i_rq {s['per_load']['i_rq']:.3f} "
          f"(ratio {s['i_rd_over_i_rq']:.2f}); speed {s['per_load']['speed']:.3f} rpm/N·m")
    an = res["analytic"]
    print(f"analytic: fault-free swing ±{an['swing_A']:.3f} A → no zero-false-alarm i_rd test before "
          f"{an['delay_bound_s']:.3f} s")
    for name in ("oracle_prbs_load", "oracle_constant_load_control"):
        print(name)
        for r in res[name]:
            d = "-" if r["delay_max_s"] is None else f"{r['delay_max_s']:.3f}"
            print(f"  τ {r['lowpass_tau_s']:<4} factor {r['factor']:<3}: threshold {r['threshold_A']:.3f} A, "
                  f"held-out alarmed {r['heldout_alarmed_runs']}/{r['heldout_runs']}, delays "
                  f"{[None if x is None else round(x, 3) for x in r['delay_s']]} (max {d} s)")
    if a.out:
        with open(a.out, "w") as fh:
            json.dump(json_safe(res), fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
