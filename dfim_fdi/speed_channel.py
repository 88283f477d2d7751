"""The DFIM speed channel from an augmented Kalman filter with a load-torque state.

The PI multiobserver's speed fault signal carries the mismatch of its first-order local
models; the speed channel of ``config/dfim_monitor_speed_kf.yaml`` comes instead from the
augmented Kalman filter of :mod:`fdi_monitor.observers.kalman_bias` on a coupled ARX(8) model
whose unmeasured load torque is a state of its own (docs/speed_channel.md).  The current
channels stay exactly those of the base monitor (observer, evaluation, thresholds), combined
by the ``channel_mix`` observer.  The speed channel's fault signal is compensated for the
current-sensor faults' leak, predicted by the filter's own dynamics (the observer's
``leak_compensation``), and its threshold rises with the fault signal's measured noise level
(the evaluation's ``noise_adaptive``; :class:`fdi_monitor.evaluation.thresholds.NoiseAdaptation`).

:func:`design_speed_channel` makes the monitor file; every choice is made on design records
only: the calibration records (:data:`monitor_design.CALIB_SEEDS`), the fault-free design
records :data:`DESIGN_FREE_SEEDS`, the design fault runs of the §4.8 scenarios (docs/method.md)
(:data:`monitor_design.DESIGN_FAULT_SEEDS`) and, for the leak compensation, the records on
:data:`DESIGN_LEAK_SEEDS`.  The held-out scoring is ``bench/bench_speed_channel.py``.

Command line (writes ``config/dfim_monitor_speed_kf.yaml`` and ``config/dfim_arx8_load.yaml``)::

    python -m dfim_fdi.speed_channel [--base config/dfim_monitor.yaml] [--out-dir config]
"""
from __future__ import annotations

import copy
import os
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import yaml

from . import monitor_design as md
from . import robustness as rb

__all__ = ["ARX_ORDER", "DESIGN_FREE_SEEDS", "LEAK_DEAD_ZONE_SIGMAS", "LEAK_WIDEN", "LEAK_HOLD_TIME",
           "LARGE_CURRENT_STEPS", "DESIGN_LEAK_SEEDS", "TAU_B", "LOAD_INTENSITY", "LOAD_TIME_CONSTANT", "TAU_EVAL",
           "FACTORS", "DESIGN_MARGIN", "NOISE_WINDOWS", "NOISE_MARGIN_HEADROOM", "identify_load_arx", "design_speed_channel", "main"]

ARX_ORDER = 8
DESIGN_FREE_SEEDS = tuple(range(630, 640))   # fault-free design records, 10 × 120 s (never scored)
# Chosen on the design records (docs/speed_channel.md): bias time constants (63 % of a sensor
# step, s) for speed and the currents; the load state's intensity ((N·m)² per sample) and
# correlation time (s); the speed evaluation low pass (s).
TAU_B = (0.07, 0.01, 0.01)
LOAD_INTENSITY = 1.0
LOAD_TIME_CONSTANT = 0.5
TAU_EVAL = 0.02
FACTORS = tuple(round(1.1 + 0.1 * i, 1) for i in range(20))   # 1.1 … 3.0
# the chosen safety factor keeps the largest speed statistic of the fault-free design records
# and of the design records with current-sensor faults at or below this fraction of the
# threshold (headroom for records the design did not see)
DESIGN_MARGIN = 0.8
# cross-leak compensation of the speed channel (BiasKalmanObserver's `leak_compensation`,
# docs/speed_channel.md), chosen on the design seeds below: the current biases' dead zone in
# multiples of their fault-free standard deviation, the widening κ and the hold time τ_h (s)
LEAK_DEAD_ZONE_SIGMAS = 2.0
LEAK_WIDEN = 1.0
LEAK_HOLD_TIME = 0.1
# design records of large current-sensor steps, beyond the 5× of the robustness conditions:
# i_rd 3 A and i_rq 1 A (the sizes of the demo's faults), and their fault-free counterparts
# (the dead zone's standard deviations), on these design seeds
LARGE_CURRENT_STEPS = ((1, 3.0), (2, 1.0))
DESIGN_LEAK_SEEDS = tuple(range(2020, 2030))
# noise-adaptive speed threshold (docs/speed_channel.md): candidate tracking times (s); the
# margin of each is the largest noise ratio of the fault-free design records at the nominal
# noise plus this headroom (rounded up to 0.05), so the nominal noise never raises the
# threshold there; the window is the one that keeps the speed statistic of the noise-×2
# design records (DESIGN_LEAK_SEEDS) lowest relative to the raised threshold
NOISE_WINDOWS = (0.25, 0.5, 1.0)
NOISE_MARGIN_HEADROOM = 0.05


def identify_load_arx(duration: float = 120.0):
    """ARX(:data:`ARX_ORDER`) with an offset and the load torque as an input measured during
    identification only (seed 0 ``identification`` run; ``R`` = the monitoring class's sensor
    noise)."""
    from dfim_fdi.plant import SCENARIOS, DfimSimulator
    from fdi_monitor.observers.kalman_bias import identify_arx

    run = DfimSimulator(seed=0, scenario="identification").run(float(duration))
    return identify_arx(run.u.reshape(-1, 1), run.y, ARX_ORDER, float(run.t[1] - run.t[0]),
                        SCENARIOS[md.SCENARIO].noise_std, md.CHANNELS, ("f_r",),
                        W=run.load_torque.reshape(-1, 1), disturbance_names=("load_torque",))


def design_speed_channel(base_monitor: str | Path, out_dir: str | Path, tau_b: Sequence[float] = TAU_B,
                         load_intensity: float = LOAD_INTENSITY, load_time_constant: float = LOAD_TIME_CONSTANT,
                         tau_eval: float = TAU_EVAL, leak_compensation: bool = True, noise_adaptive: bool = True,
                         processes: int | None = None, log=print) -> dict[str, Any]:
    """The monitor mapping (speed from the load-aware Kalman filter, currents from ``base_monitor``).

    1. :func:`identify_load_arx`, written to ``out_dir/dfim_arx8_load.yaml``.
    2. Bias intensities for a 63 % step response in ``tau_b``
       (:func:`~fdi_monitor.observers.kalman_bias.bias_intensity_for_time_constant`).
    3. Speed evaluation: low pass ``tau_eval`` and the activity-adaptive threshold of the base
       monitor's variant, calibrated on :data:`monitor_design.CALIB_SEEDS`; the safety factor
       is the smallest of :data:`FACTORS` for which neither a fault-free design record
       (:data:`DESIGN_FREE_SEEDS`) nor a design record with a current-sensor fault (the
       current steps, pulses and drifts of :func:`dfim_fdi.robustness.design_conditions` on
       :data:`dfim_fdi.robustness.DESIGN_SEEDS`) lets the speed statistic exceed
       :data:`DESIGN_MARGIN` × threshold (no false alarm, no cross flag, with headroom).
       With ``leak_compensation`` (the default) the speed channel's fault signal is
       compensated for the current faults' leak (``BiasKalmanObserver``'s
       ``leak_compensation``: dead zone :data:`LEAK_DEAD_ZONE_SIGMAS` × the fault-free standard
       deviation of the current-bias estimates on :data:`DESIGN_LEAK_SEEDS`, widening
       :data:`LEAK_WIDEN`, hold :data:`LEAK_HOLD_TIME`), and the records of step 3 also include
       the large current steps :data:`LARGE_CURRENT_STEPS` on :data:`DESIGN_LEAK_SEEDS`.
    4. With ``noise_adaptive`` (the default), the speed threshold's noise adaptation
       (:class:`~fdi_monitor.evaluation.thresholds.NoiseAdaptation`): the calibrated level
       is the median ``|Δx|`` of the speed fault signal on the calibration records; for
       each tracking time of :data:`NOISE_WINDOWS` the margin is the largest noise ratio of
       the nominal-noise fault-free design records (:data:`DESIGN_FREE_SEEDS` and
       :data:`DESIGN_LEAK_SEEDS`) plus :data:`NOISE_MARGIN_HEADROOM`, rounded up to 0.05;
       the tracking time kept is the one with the lowest largest speed statistic / threshold
       on the noise-×2 fault-free records of :data:`DESIGN_LEAK_SEEDS`.
    5. The reported speed estimate's low pass, chosen by
       :func:`monitor_design.choose_estimate_tau` on the §4.8-scenario design runs.

    Returns ``{"document": mapping, "design": {...}}``; raises ``RuntimeError`` if no factor
    passes."""
    from fdi_monitor.observers.kalman_bias import bias_intensity_for_time_constant

    base_monitor, out_dir = Path(base_monitor), Path(out_dir)
    base = yaml.safe_load(base_monitor.read_text())
    arx = identify_load_arx()
    arx_path = out_dir / "dfim_arx8_load.yaml"
    arx.save(arx_path, header=f"Coupled ARX({ARX_ORDER}) DFIM model with offset and the load torque as an "
                              "unmeasured input (least squares, seed 0 identification run, 120 s); "
                              "made by dfim_fdi.speed_channel")
    qd, tau_d = [float(load_intensity)], [float(load_time_constant)]
    qb = bias_intensity_for_time_constant(arx, tau_b, disturbance_intensity=qd, disturbance_time_constant=tau_d)
    pi_cfg = dict(base["observer"])
    if isinstance(pi_cfg.get("model"), str):   # relative to the new monitor file's directory
        pi_cfg["model"] = os.path.relpath((base_monitor.parent / pi_cfg["model"]).resolve(), out_dir.resolve())
    kf_cfg = {"kind": "kalman_bias", "model": arx_path.name, "bias_intensity": qb.tolist(),
              "disturbance_intensity": qd, "disturbance_time_constant": tau_d}
    leak_runs = []
    if leak_compensation:
        leak_runs = rb.simulate_many([{"seed": int(s), "duration": rb.DURATION, "faults": faults}
                                      for faults in [{}] + [rb._step(j, size) for j, size in LARGE_CURRENT_STEPS]
                                      for s in DESIGN_LEAK_SEEDS], processes)
        kf = md.build_observer(kf_cfg, out_dir)
        b_free = []
        for r in leak_runs[:len(DESIGN_LEAK_SEEDS)]:
            kf.reset(r["u"][0], r["y"][0])
            b_free.append(np.asarray(kf.run_batch(r["u"], r["y"]).f_hat)[r["t"] >= 1.0])
        sd = np.std(np.concatenate(b_free), axis=0)
        dead_zone = [0.0] + [float(LEAK_DEAD_ZONE_SIGMAS * v) for v in sd[1:]]
        kf_cfg["leak_compensation"] = {"channels": [md.CHANNELS[0]], "dead_zone": dead_zone,
                                       "widen": float(LEAK_WIDEN), "hold_time": float(LEAK_HOLD_TIME)}
        log(f"  leak compensation: dead zone {dead_zone}")
    mix = {"kind": "channel_mix", "observers": [pi_cfg, kf_cfg], "source": [1, 0, 0]}
    obs = md.build_observer(mix, out_dir)
    ts = obs.sample_time
    calib = md.simulate_many([{"seed": s, "duration": md.RUN_DURATION} for s in md.CALIB_SEEDS], processes)
    free = md.simulate_many([{"seed": s, "duration": md.RUN_DURATION} for s in DESIGN_FREE_SEEDS], processes)
    leak_conds = [c for c in rb.design_conditions() if c["kind"] in ("step", "pulses", "drift")
                  and "speed" not in c["faults"]]
    free += rb.simulate_many([dict(c, seed=int(s)) for c in leak_conds for s in rb.DESIGN_SEEDS], processes)
    free += leak_runs[len(DESIGN_LEAK_SEEDS):]
    sig_c = [md.observe(obs, r)["fault_signal"] for r in calib]
    sig_f = [md.observe(obs, r)["fault_signal"] for r in free]
    variant = copy.deepcopy(md.VARIANTS[base["provenance"].get("variant", "lowpass_0.05s_activity_auto")])
    variant["evaluation"]["tau"] = float(tau_eval)
    chosen, trace = None, []
    for factor in FACTORS:
        var = copy.deepcopy(variant)
        var["calibration"]["factor"] = [factor]
        ev_s = md.calibrate_variant(var, sig_c, [r["u"] for r in calib], ts, skip=1.0)
        worst = 0.0
        for x, r in zip(sig_f, free):
            e = md.evaluate(ev_s, x, r["u"], ts)
            k = r["t"] >= 1.0
            worst = max(worst, float(np.max(e["statistic"][k, 0] / e["threshold"][k, 0])))
        trace.append({"factor": factor, "design_worst_ratio": worst})
        log(f"  speed factor {factor}: largest speed statistic / threshold on the design records {worst:.3f}")
        if worst <= DESIGN_MARGIN:
            chosen = (factor, ev_s)
            break
    if chosen is None:
        raise RuntimeError("design_speed_channel: no safety factor kept the design records below the margin")
    factor, ev_s = chosen
    ev_base = {k: v for k, v in base["evaluation"].items() if k != "source"}
    ev = copy.deepcopy(ev_base)
    tau_cur = ev_base["tau"] if not isinstance(ev_base["tau"], list) else ev_base["tau"][1]
    tau_all = ev_base["tau"] if isinstance(ev_base["tau"], list) else [tau_cur] * 3
    ev["tau"] = [float(tau_eval)] + [float(v) for v in tau_all[1:]]
    ev["thresholds"] = [ev_s["thresholds"][0]] + list(ev_base["thresholds"][1:])
    ad = ev_base["adaptive"]
    decay = ad["decay_tau"] if isinstance(ad["decay_tau"], list) else [ad["decay_tau"]] * 3
    ev["adaptive"] = dict(ad, gain=[ev_s["adaptive"]["gain"][0]] + list(ad["gain"][1:]),
                          decay_tau=[ev_s["adaptive"]["decay_tau"][0]] + list(decay[1:]))
    noise_design = None
    if noise_adaptive:
        noise_design = _design_noise_adaptation(ev, obs, sig_c, calib, processes, log)
        ev["noise_adaptive"] = noise_design["noise_adaptive"]
    djobs = md.design_fault_jobs(md.DESIGN_FAULT_SEEDS, 40.0)
    druns = md.simulate_many(djobs, processes)
    for j, r in zip(djobs, druns):
        r["name"] = j["name"]
    est_tau = md.choose_estimate_tau(druns, [md.observe(obs, r)["fault_signal"] for r in druns], ts)
    doc = copy.deepcopy(base)
    doc["observer"] = mix
    doc["evaluation"] = {"source": "fault_signal", **ev}
    if isinstance(doc.get("estimate"), dict) and "lowpass_tau" in doc["estimate"]:   # a low-pass estimate block
        doc["estimate"] = dict(doc["estimate"], lowpass_tau=[est_tau[0]] + list(doc["estimate"]["lowpass_tau"][1:]))
    doc["provenance"] = dict(base.get("provenance") or {}, speed_channel={
        "made_by": "dfim_fdi.speed_channel", "arx_order": ARX_ORDER, "tau_b": list(tau_b),
        "load_intensity": float(load_intensity), "load_time_constant": float(load_time_constant),
        "tau_eval": float(tau_eval), "safety_factor": factor, "design_margin": DESIGN_MARGIN,
        **({"leak_compensation": {"dead_zone_sigmas": LEAK_DEAD_ZONE_SIGMAS, "design_seeds": list(DESIGN_LEAK_SEEDS),
                                  "large_current_steps": [[md.CHANNELS[j], size] for j, size in LARGE_CURRENT_STEPS]}}
           if leak_compensation else {}),
        **({"noise_adaptive": {"design_seeds": list(DESIGN_FREE_SEEDS) + list(DESIGN_LEAK_SEEDS),
                               "noise_x2_design_seeds": list(DESIGN_LEAK_SEEDS),
                               "windows": list(NOISE_WINDOWS), "trace": noise_design["trace"]}}
           if noise_design else {}),
        "calibration_seeds": list(md.CALIB_SEEDS), "design_free_seeds": list(DESIGN_FREE_SEEDS),
        "design_current_fault_seeds": list(rb.DESIGN_SEEDS),
        "estimate_design_seeds": list(md.DESIGN_FAULT_SEEDS)})
    return {"document": doc, "design": {"bias_intensity": qb.tolist(), "factor_trace": trace,
                                        "estimate_tau": list(est_tau)}}


def _design_noise_adaptation(ev: dict, obs, sig_c: list, calib: list, processes, log) -> dict:
    """Step 4 of :func:`design_speed_channel`: ``{"noise_adaptive": section, "trace": [...]}``
    for the evaluation section ``ev`` (thresholds already chosen) of observer ``obs``."""
    from fdi_monitor.evaluation.evaluator import ResidualEvaluator
    from fdi_monitor.evaluation.thresholds import calibrate_noise_level

    ts = obs.sample_time
    skip = int(round(1.0 / ts))
    level = calibrate_noise_level([x for x in sig_c], skip=skip)
    level = [float(level[0])] + [0.0] * (len(level) - 1)   # the speed channel only
    nominal = md.simulate_many([{"seed": s, "duration": md.RUN_DURATION} for s in DESIGN_FREE_SEEDS], processes)
    nominal += rb.simulate_many([{"seed": int(s), "duration": rb.DURATION} for s in DESIGN_LEAK_SEEDS], processes)
    noisy = rb.simulate_many([{"seed": int(s), "duration": rb.DURATION, "noise_std": [2 * v for v in rb._NOISE]}
                              for s in DESIGN_LEAK_SEEDS], processes)
    sig_n = [md.observe(obs, r)["fault_signal"] for r in nominal]
    sig_x2 = [md.observe(obs, r)["fault_signal"] for r in noisy]

    def run(section, x, r):
        ev_obj = ResidualEvaluator.from_config(dict(ev, noise_adaptive=section), x.shape[1], ts)
        S, T, _, _, _ = ev_obj.batch_pattern(x, r["u"])
        k = r["t"] >= 1.0
        return S[k, 0] / T[k, 0], ev_obj.noise_ratio[k, 0]

    trace, best = [], None
    for window in NOISE_WINDOWS:
        probe = {"level": level, "window_s": float(window), "margin": 1.0}
        rho = max(float(run(probe, x, r)[1].max()) for x, r in zip(sig_n, nominal))
        margin = float(np.ceil((rho + NOISE_MARGIN_HEADROOM) / 0.05 - 1e-9) * 0.05)
        section = {"level": level, "window_s": float(window), "margin": round(margin, 2)}
        worst = max(float(run(section, x, r)[0].max()) for x, r in zip(sig_x2, noisy))
        trace.append({"window_s": float(window), "nominal_max_ratio": round(rho, 4), "margin": section["margin"],
                      "noise_x2_worst": round(worst, 4)})
        log(f"  noise adaptation: window {window} s, largest nominal ratio {rho:.3f} -> margin "
            f"{section['margin']}, noise x2 largest speed statistic / threshold {worst:.3f}")
        if best is None or worst < best[0]:
            best = (worst, section)
    return {"noise_adaptive": best[1], "trace": trace}


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m dfim_fdi.speed_channel [--base FILE] [--out-dir DIR]``: design and write
    ``DIR/dfim_monitor_speed_kf.yaml`` (and its ARX model)."""
    import argparse

    from fdi_monitor.resources import config_path

    parser = argparse.ArgumentParser(prog="python -m dfim_fdi.speed_channel", description=main.__doc__.split("\n")[0])
    parser.add_argument("--base", default=None, help="base monitor (default: config/dfim_monitor.yaml)")
    parser.add_argument("--out-dir", default=None, help="directory to write to (default: the base's)")
    args = parser.parse_args(argv)
    base = Path(args.base) if args.base else config_path("dfim_monitor.yaml")
    out_dir = Path(args.out_dir) if args.out_dir else base.parent
    res = design_speed_channel(base, out_dir)
    path = md.write_monitor(out_dir / "dfim_monitor_speed_kf.yaml", res["document"],
                            header="DFIM fault monitor with the speed channel from an augmented Kalman filter "
                                   "with a load-torque state (docs/speed_channel.md); current channels as the base "
                                   "monitor. Made by `python -m dfim_fdi.speed_channel`")
    print(f"wrote {path} (speed factor {res['document']['provenance']['speed_channel']['safety_factor']})")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
