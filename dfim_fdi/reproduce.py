"""Reproducing seed 000 (``fdi-monitor reproduce seed000 --out DIR``): every table as JSON and
every figure as PNG in DIR (docs/method.md §4, §4.8–4.10; docs/seed000.md).

1. *Published six-model plant* (docs/method.md §4): :func:`dfim_fdi.published_plant.published_plant_study`
   (the observer area's study: fault estimates for step and sinusoid faults, relative RMSE of
   published vs LMI-feasibility vs H2 gains) → ``d1_published_plant.json`` + figures.
2. *Nonlinear DFIM simulator with the identified multi-model* (docs/method.md §4.9 protocol, see
   :mod:`dfim_fdi.monitor_design`): for each observer (docs/method.md §4.9 simple gains; designed gains if
   shipped; membership vs adaptive validities) and each evaluation variant: thresholds from
   6 × 120 s fault-free runs, false alarms on 5 × 120 s held-out fault-free runs (10 min),
   docs/method.md §4.8 sinusoidal faults one at a time and all together, the experimental-style scenario;
   detection delay, isolation (Table 3), fault-estimate NRMSE of the raw ``M f̂`` and of the
   reported estimate (its low pass chosen per channel on separate design fault runs,
   :func:`dfim_fdi.monitor_design.choose_estimate_tau`); minimal detectable fault per
   sensor (bisection, 3 of 3 realisations) for the baseline and the chosen monitor →
   ``dfim_*.json``; the chosen monitor file ``dfim_monitor.yaml``.
3. Figures like 6–12 (``fig*.png``).

``quick=True`` shortens every run (for tests); the numbers are then not the published ones.
"""
from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from fdi_monitor import metrics
from fdi_monitor.evaluation import FaultEstimateFilter
from fdi_monitor.plaindata import json_safe

from . import monitor_design as md

__all__ = ["main", "dfim_study", "design_monitor", "minimal_detectable", "published_plant_part"]

TARGET_DELAY = (0.5, 1.0, 0.5)          # s: detection-delay targets of docs/seed000.md (speed, i_rd, i_rq)
B11_DELAY = (1.3, 1.8, 0.8)             # s: docs/method.md §4.9 (τe = 1 s)
B11_MIN_DETECTABLE = (1.4, 0.70, 0.23)  # rpm, A, A
B12_DELAY = (0.12, 0.87, 0.28)
B12_MIN_DETECTABLE = (0.15, 0.34, 0.13)
SKIP = 1.0                               # s ignored at the start of every record (warm start)
BASELINE = ("decoupled1_membership", "b11_lowpass_1s")   # docs/method.md §4.9's design
QUICK_VARIANTS = ("b11_lowpass_1s", "lowpass_0.2s_activity", "lowpass_0.05s_activity_auto")


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating,)):
        return None if not np.isfinite(o) else float(o)
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.bool_,)):
        return bool(o)
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def _r(values, nd: int = 3) -> list:
    """Round a list that may contain None/NaN (for log lines)."""
    out = []
    for v in values:
        out.append(None if v is None or (isinstance(v, float) and not math.isfinite(v)) else round(float(v), nd))
    return out


def _write_json(out: Path, name: str, data: Any) -> Path:
    path = out / name
    path.write_text(json.dumps(json_safe(data), indent=2, default=_json_default) + "\n")
    return path


# ------------------------------------------------------------------------------------------
# settings
# ------------------------------------------------------------------------------------------
def _settings(quick: bool) -> dict[str, Any]:
    if quick:
        return {"calib": [(s, 20.0) for s in md.CALIB_SEEDS[:2]], "heldout": [(s, 20.0) for s in md.HELDOUT_SEEDS[:1]],
                "fault_seeds": md.FAULT_SEEDS[:1], "fault_duration": 12.0, "exp_duration": 25.0,
                "exp": {"speed_start": 15.0, "speed_end": 22.0, "cur_start": 8.0, "cur_end": 12.0},
                "bisection_steps": 3, "mdf_seeds": md.FAULT_SEEDS[:1], "mdf_periods": 0.25,
                "design_seeds": md.DESIGN_FAULT_SEEDS[:1]}
    return {"calib": [(s, md.RUN_DURATION) for s in md.CALIB_SEEDS],
            "heldout": [(s, md.RUN_DURATION) for s in md.HELDOUT_SEEDS],
            "fault_seeds": md.FAULT_SEEDS, "fault_duration": 40.0, "exp_duration": 140.0, "exp": None,
            "bisection_steps": 7, "mdf_seeds": md.FAULT_SEEDS, "mdf_periods": 1.0,
            "design_seeds": md.DESIGN_FAULT_SEEDS}


def _model_path(model: str | Path | None = None) -> Path:
    from fdi_monitor.resources import config_path

    if model is not None:
        path = Path(model)
        if not path.is_file():
            raise FileNotFoundError(f"`model` = {str(model)!r}: file not found")
        return path.resolve()
    try:
        return config_path("dfim_multimodel.yaml")
    except FileNotFoundError:
        raise FileNotFoundError(
            "config/dfim_multimodel.yaml (the identified DFIM multi-model, docs/method.md §3) is missing: "
            "run `fdi-monitor identify` first") from None


RICH_ORDER = 8   # docs/method.md §4.10's peer uses a coupled ARX(8); the order test plateaus at 8–12 there


def rich_model(out: Path, quick: bool = False, log=print) -> Path:
    """A richer identified multi-model: same data and clustering as the shipped model (seed 0,
    120 s identification run, docs/method.md §3), but ARX order :data:`RICH_ORDER` per output with
    AIC-selected coupling to the other outputs (identification area's pipeline,
    :func:`fdi_monitor.identification.pipeline.identify_multimodel`).  Cached in ``out``."""
    from dfim_fdi.plant import DfimSimulator
    from fdi_monitor.identification.pipeline import IdentificationOptions, identify_multimodel

    order = 4 if quick else RICH_ORDER
    path = out / f"dfim_multimodel_arx{order}_coupled.yaml"
    if path.is_file():
        return path.resolve()
    t0 = time.time()
    run = DfimSimulator(seed=0, scenario="identification").run(30.0 if quick else 120.0)
    opts = IdentificationOptions(order_method="fixed", fixed_order=order, coupling="aic")
    res = identify_multimodel(run.u.reshape(-1, 1), run.y, run.t[1] - run.t[0], opts,
                              output_names=md.CHANNELS, output_units=md.UNITS, input_names=("f_r",),
                              provenance={"made_by": "dfim_fdi.reproduce.rich_model", "seed": 0,
                                          "duration": float(run.t[-1] + run.t[1])})
    res.model.save(path, header=f"Richer DFIM multi-model (ARX({order}) per output, AIC coupling), "
                                f"made by `fdi-monitor reproduce seed000`")
    log(f"  identified the ARX({order}) coupled multi-model in {time.time() - t0:.1f} s → {path.name}")
    return path.resolve()


def _observer_candidates(models: Mapping[str, Path]) -> dict[str, dict]:
    """Observers compared, per model: docs/method.md §4.9's simple design (K_P = 0, K_I = 0.1, which the
    H2 design of docs/method.md §4.2 reproduces on these models: K_P ≈ 0, K_I = 0.099) with membership
    validities; the adaptive-validity variants are added by :func:`dfim_study`."""
    return {f"{name}_membership": md.default_observer_config(str(path)) for name, path in models.items()}


# ------------------------------------------------------------------------------------------
# the DFIM study
# ------------------------------------------------------------------------------------------
def _fault_jobs(st: Mapping[str, Any]) -> list[dict]:
    jobs = []
    dur = st["fault_duration"]
    for seed in st["fault_seeds"]:
        for name, on in (("speed", (1, 0, 0)), ("i_rd", (0, 1, 0)), ("i_rq", (0, 0, 1)), ("all", (1, 1, 1))):
            jobs.append({"name": f"b10_{name}", "seed": seed, "duration": dur,
                         "faults": md.sinusoid_faults(on=tuple(bool(o) for o in on))})
        if st["exp"] is None:
            ef = md.experimental_faults()
        else:
            e = st["exp"]
            ef = md.experimental_faults()
            ef["speed"].update(start=e["speed_start"], end=e["speed_end"])
            ef["i_rq"].update(start=e["cur_start"], end=e["cur_end"])
        jobs.append({"name": "experimental", "seed": seed, "duration": st["exp_duration"], "faults": ef})
    return jobs


def _windows(run: Mapping[str, np.ndarray]) -> np.ndarray:
    return run["faults"] != 0


def _fault_metrics(ev: Mapping[str, np.ndarray], run: Mapping[str, np.ndarray], obs: Mapping[str, np.ndarray],
                   estimate_tau: Sequence[float]) -> dict[str, Any]:
    """Delays, false alarms / cross flags, isolation and fault-estimate NRMSE of one fault run;
    ``obs["fault_estimate"]`` is the reported estimate (the monitor's ``estimate`` filter with
    ``estimate_tau``), ``obs["fault_signal"]`` the raw ``M f̂``."""
    t = run["t"]
    active = _windows(run)
    valid = t >= SKIP
    delays, nrmse, nrmse_rep = [], [], []
    for j in range(3):
        win = metrics.fault_windows(active[:, j], t)
        if not win:
            delays.append(None)
            nrmse.append(None)
            nrmse_rep.append(None)
            continue
        onset, end = win[0][0], win[-1][1]
        delays.append(metrics.detection_delay(t, ev["detected"][:, j], onset, end))
        nrmse.append(md.estimate_nrmse(run["faults"], obs["fault_signal"], t, j))
        nrmse_rep.append(md.estimate_nrmse(run["faults"], obs["fault_estimate"], t, j))
    # false alarms: detections on a channel whose fault is not active (incl. cross flags),
    # with a 2 s grace after a fault ends (the filters' memory)
    fa = metrics.false_alarms(t[valid], ev["detected"][valid], active[valid], grace=2.0)
    # isolation: over samples with any isolation inside fault windows
    any_active = active.any(axis=1)
    iso = metrics.isolation_accuracy(ev["isolated"], active, mask=any_active & valid)
    wrong_any = bool((ev["isolated"] & ~active)[valid & any_active].any())
    return {"delay_s": delays, "fault_nrmse": nrmse, "fault_nrmse_reported": nrmse_rep,
            "estimate_lowpass_tau": list(estimate_tau), "false_alarm_episodes": fa["episodes"].tolist(),
            "isolation": iso, "wrong_isolation_anywhere": wrong_any}


def _summarise(per_run: list[dict]) -> dict[str, Any]:
    """Mean/max of delays and NRMSE per scenario over realisations."""
    by: dict[str, list[dict]] = {}
    for r in per_run:
        by.setdefault(r["name"], []).append(r)
    out = {}
    for name, rs in by.items():
        d = np.array([[np.nan if v is None else v for v in r["delay_s"]] for r in rs], dtype=float)
        n = np.array([[np.nan if v is None else v for v in r["fault_nrmse"]] for r in rs], dtype=float)
        nf = np.array([[np.nan if v is None else v for v in r["fault_nrmse_reported"]] for r in rs], dtype=float)
        with np.errstate(all="ignore"):
            import warnings

            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                out[name] = {
                    "delay_mean_s": np.nanmean(d, axis=0).tolist() if d.size else None,
                    "delay_max_s": np.nanmax(d, axis=0).tolist() if d.size else None,
                    "missed": int(np.sum(np.isnan(d) & ~np.isnan(n))) if d.size else 0,
                    "fault_nrmse_mean": np.nanmean(n, axis=0).tolist() if n.size else None,
                    "fault_nrmse_reported_mean": np.nanmean(nf, axis=0).tolist() if nf.size else None,
                    "false_alarm_episodes": int(sum(sum(r["false_alarm_episodes"]) for r in rs)),
                    "isolation_exact_mean": float(np.nanmean([r["isolation"]["exact"] if r["isolation"]["exact"]
                                                              is not None else np.nan for r in rs])),
                    "wrong_isolation_runs": int(sum(r["wrong_isolation_anywhere"] for r in rs)),
                    "realisations": len(rs)}
    return out


def _score(summary: Mapping[str, Any], heldout_fa: int) -> float:
    """Lower is better: infinite with held-out false alarms or missed docs/method.md §4.8 faults; otherwise
    the mean delay of the single-fault scenarios relative to the targets."""
    if heldout_fa > 0:
        return math.inf
    tot = []
    for j, name in enumerate(("b10_speed", "b10_i_rd", "b10_i_rq")):
        s = summary.get(name)
        if s is None or s["missed"] > 0 or s["delay_max_s"][j] is None or not np.isfinite(s["delay_max_s"][j]):
            return math.inf
        tot.append(s["delay_max_s"][j] / TARGET_DELAY[j])
    return float(np.mean(tot))


def minimal_detectable(observer_cfg: Mapping[str, Any], ev_cfg: Mapping[str, Any], base_dir: Path,
                       seeds: Sequence[int], steps: int = 7, periods: float = 1.0,
                       processes: int | None = None) -> dict[str, Any]:
    """Smallest docs/method.md §4.8-shaped sinusoid amplitude per sensor detected (on its own channel) in
    every realisation, within ``periods`` periods after onset, by bisection in log amplitude
    between 1 % and 200 % of the §4.8 amplitude (docs/method.md §4.9's definition: 3 of 3)."""
    obs = md.build_observer(observer_cfg, base_dir)
    ts = obs.sample_time
    result = {}
    for j, ch in enumerate(md.CHANNELS):
        lo, hi = math.log(0.01 * md.B10_AMPLITUDES[j]), math.log(2.0 * md.B10_AMPLITUDES[j])
        dur = md.ONSET + periods / md.B10_FREQUENCIES[j]

        def detected_all(amp: float) -> bool:
            on = [False, False, False]
            on[j] = True
            amps = [0.0, 0.0, 0.0]
            amps[j] = amp
            jobs = [{"seed": s, "duration": dur, "faults": md.sinusoid_faults(amps, on)} for s in seeds]
            for run in md.simulate_many(jobs, processes):
                o = md.observe(obs, run)
                ev = md.evaluate(ev_cfg, o["fault_signal"], run["u"], ts)
                t = run["t"]
                if np.isnan(metrics.detection_delay(t, ev["detected"][:, j], md.ONSET)):
                    return False
            return True

        if not detected_all(math.exp(hi)):
            result[ch] = None
            continue
        for _ in range(steps):
            mid = 0.5 * (lo + hi)
            if detected_all(math.exp(mid)):
                hi = mid
            else:
                lo = mid
        result[ch] = math.exp(hi)
    return {"amplitude": [result[c] for c in md.CHANNELS], "units": list(md.UNITS),
            "seeds": list(seeds), "window_periods": periods, "resolution_factor": math.exp((math.log(200.0)) / 2 ** steps)}


def dfim_study(out: Path, quick: bool = False, processes: int | None = None, log=print,
               model: str | Path | None = None, rich: bool = True) -> dict[str, Any]:
    """Part 2 of the reproduction; returns the results and writes ``dfim_*.json``.

    ``model`` overrides the shipped ``config/dfim_multimodel.yaml``."""
    st = _settings(quick)
    model_path = _model_path(model)
    base_dir = model_path.parent
    t0 = time.time()
    calib_runs = md.simulate_many([{"seed": s, "duration": d} for s, d in st["calib"]], processes)
    held_runs = md.simulate_many([{"seed": s, "duration": d} for s, d in st["heldout"]], processes)
    fjobs = _fault_jobs(st)
    fault_runs = md.simulate_many(fjobs, processes)
    for j, r in zip(fjobs, fault_runs):
        r["name"] = j["name"]
    # design fault runs (other seeds): only for choosing the reported estimate's low pass
    djobs = md.design_fault_jobs(st["design_seeds"], st["fault_duration"])
    design_runs = md.simulate_many(djobs, processes)
    for j, r in zip(djobs, design_runs):
        r["name"] = j["name"]
    log(f"  simulated {len(calib_runs) + len(held_runs) + len(fault_runs) + len(design_runs)} runs in "
        f"{time.time() - t0:.1f} s")

    # docs/method.md §4.9's baseline model is the decoupled first-order WLS multi-model (§3); the
    # identification area ships it as dfim_multimodel_decoupled.yaml next to the default model
    # --quick (tests): fewer variants and no ARX(8) identification; numbers are not the reported ones
    variants = md.VARIANTS if not quick else {k: md.VARIANTS[k] for k in QUICK_VARIANTS}
    rich = rich and not quick
    models = {}
    dec = model_path.parent / "dfim_multimodel_decoupled.yaml"
    models["decoupled1"] = dec if (model is None and dec.is_file()) else model_path
    if models["decoupled1"] != model_path:
        models["shipped"] = model_path
    if rich:
        models["arx%d" % (4 if quick else RICH_ORDER)] = rich_model(out, quick, log)
    observers_cfg = _observer_candidates(models)
    # adaptive validities (docs/method.md §4.6) with the same gains: σ = 10 × the fault-free spread of
    # M f̂ of the membership observer (safeguard 1: large compared with the correct model's
    # residual; docs/method.md §4 used 30 × the fault amplitudes on the published models)
    for name, path in models.items():
        obs0 = md.build_observer(observers_cfg[f"{name}_membership"], path.parent)
        ff = [md.observe(obs0, r)["fault_signal"] for r in calib_runs]
        spread = np.concatenate(ff).std(axis=0)
        sigma = (10.0 * np.maximum(spread, 1e-3)).tolist()
        observers_cfg[f"{name}_adaptive"] = md.default_observer_config(
            str(path), validity="adaptive", adaptive={"sigma": sigma, "form": "exponential", "filter_tau": 0.0})
    table: dict[str, Any] = {}
    best = (math.inf, None, None)
    calibrated: dict[tuple[str, str], dict] = {}
    observed: dict[str, dict] = {}
    estimate_taus: dict[str, list[float]] = {}
    for oname, ocfg in observers_cfg.items():
        obs = md.build_observer(ocfg, base_dir)
        ts = obs.sample_time
        o_cal = [md.observe(obs, r) for r in calib_runs]
        o_held = [md.observe(obs, r) for r in held_runs]
        o_fault = [md.observe(obs, r) for r in fault_runs]
        # the reported fault estimate: per-channel low pass chosen on the design runs only
        est_info: dict = {}
        est_tau = md.choose_estimate_tau(design_runs, [md.observe(obs, r)["fault_signal"] for r in design_runs],
                                         ts, info=est_info)
        for o in o_fault:
            o["fault_estimate"] = FaultEstimateFilter(3, ts, est_tau).batch(o["fault_signal"])
        estimate_taus[oname] = est_tau
        observed[oname] = {"fault": o_fault}
        ff_stats = {"fault_signal_std": np.concatenate([o["fault_signal"][int(SKIP / ts):] for o in o_cal]).std(0),
                    "fault_signal_max": np.abs(np.concatenate([o["fault_signal"][int(SKIP / ts):] for o in o_cal])).max(0),
                    "fault_signal_mean": np.concatenate([o["fault_signal"][int(SKIP / ts):] for o in o_cal]).mean(0)}
        table[oname] = {"observer": ocfg, "fault_free": ff_stats, "estimate": est_info, "variants": {}}
        for vname, var in variants.items():
            cal_info: dict = {}
            ev_cfg = md.calibrate_variant(var, [o["fault_signal"] for o in o_cal], [r["u"] for r in calib_runs],
                                          ts, skip=SKIP, info=cal_info)
            calibrated[(oname, vname)] = ev_cfg
            fa_total = 0
            fa_minutes = 0.0
            for r, o in zip(held_runs, o_held):
                ev = md.evaluate(ev_cfg, o["fault_signal"], r["u"], ts)
                m = r["t"] >= SKIP
                fa_total += int(metrics.alarm_episodes(ev["detected"][m]).sum())
                fa_minutes += (r["t"][-1] - SKIP) / 60.0
            per_run = []
            for r, o in zip(fault_runs, o_fault):
                ev = md.evaluate(ev_cfg, o["fault_signal"], r["u"], ts)
                per_run.append({"name": r["name"], "seed": r["seed"], **_fault_metrics(ev, r, o, est_tau)})
            summ = _summarise(per_run)
            score = _score(summ, fa_total)
            table[oname]["variants"][vname] = {"evaluation": ev_cfg, "calibration": cal_info,
                                              "heldout_false_alarm_episodes": fa_total,
                                              "heldout_minutes": fa_minutes, "scenarios": summ, "runs": per_run,
                                              "score": score}
            log(f"  {oname:22s} {vname:24s} FA={fa_total:3d} score={score:.3f} "
                + " ".join(f"{k}:{_r(v['delay_max_s'], 2)}" for k, v in summ.items()
                           if k.startswith("b10_") and v["delay_max_s"] is not None))
            if score < best[0]:
                best = (score, oname, vname)
    if best[1] is None:  # nothing passed: fall back to the baseline, reported as such
        best = (math.inf, *BASELINE)
    _, bo, bv = best
    log(f"  chosen: observer {bo}, evaluation {bv}")
    mdf = {}
    for label, (oname, vname) in {"b11_baseline": BASELINE, "chosen": (bo, bv)}.items():
        if label == "chosen" and (oname, vname) == BASELINE:
            mdf[label] = mdf["b11_baseline"]
            continue
        t1 = time.time()
        mdf[label] = {"observer": oname, "variant": vname,
                      **minimal_detectable(observers_cfg[oname], calibrated[(oname, vname)], base_dir,
                                           st["mdf_seeds"], st["bisection_steps"], st["mdf_periods"], processes)}
        log(f"  minimal detectable ({label}: {oname}/{vname}): {_r(mdf[label]['amplitude'])} "
            f"[{time.time() - t1:.1f} s]")
    validity_cmp = {}
    for oname in table:
        v = table[oname]["variants"]
        validity_cmp[oname] = {vn: {"heldout_false_alarm_episodes": vv["heldout_false_alarm_episodes"],
                                    "thresholds": vv["evaluation"]["thresholds"],
                                    "delay_max_s": {k: s["delay_max_s"] for k, s in vv["scenarios"].items()},
                                    "fault_nrmse_mean": {k: s["fault_nrmse_mean"] for k, s in vv["scenarios"].items()},
                                    "score": vv["score"]} for vn, vv in v.items()}
        validity_cmp[oname]["fault_free"] = table[oname]["fault_free"]
    results = {"model": str(model_path), "quick": quick, "settings": st, "table": table,
               "chosen": {"observer": bo, "variant": bv, "evaluation": calibrated[(bo, bv)],
                          "observer_config": observers_cfg[bo], "estimate_tau": estimate_taus[bo]},
               "minimal_detectable": mdf, "validities": validity_cmp,
               "references": {"b11_delay_s": B11_DELAY, "b11_min_detectable": B11_MIN_DETECTABLE,
                              "b12_delay_s": B12_DELAY, "b12_min_detectable": B12_MIN_DETECTABLE,
                              "target_delay_s": TARGET_DELAY}}
    # compact headline table
    head = {}
    for label, (oname, vname) in {"b11_baseline": BASELINE, "chosen": (bo, bv)}.items():
        vv = table[oname]["variants"][vname]
        sc = vv["scenarios"]
        head[label] = {"observer": oname, "variant": vname,
                       "heldout_false_alarm_episodes": vv["heldout_false_alarm_episodes"],
                       "heldout_minutes": vv["heldout_minutes"],
                       "delay_max_s": [sc[f"b10_{c}"]["delay_max_s"][j] for j, c in enumerate(md.CHANNELS)],
                       "delay_all_three_max_s": sc["b10_all"]["delay_max_s"],
                       "fault_nrmse_single": [sc[f"b10_{c}"]["fault_nrmse_mean"][j] for j, c in enumerate(md.CHANNELS)],
                       "fault_nrmse_all_three": sc["b10_all"]["fault_nrmse_mean"],
                       "fault_nrmse_reported_single": [sc[f"b10_{c}"]["fault_nrmse_reported_mean"][j]
                                                       for j, c in enumerate(md.CHANNELS)],
                       "fault_nrmse_reported_all_three": sc["b10_all"]["fault_nrmse_reported_mean"],
                       "estimate_lowpass_tau": estimate_taus[oname],
                       "estimate_design": table[oname]["estimate"],
                       "cross_flag_episodes": {k: s["false_alarm_episodes"] for k, s in sc.items()},
                       "wrong_isolation_runs": {k: s["wrong_isolation_runs"] for k, s in sc.items()},
                       "experimental": sc["experimental"],
                       "minimal_detectable": mdf[label]["amplitude"],
                       "thresholds": vv["evaluation"]["thresholds"]}
    results["headline"] = head
    _write_json(out, "dfim_headline.json", {**head, "references": results["references"]})
    _write_json(out, "dfim_variants.json", {o: {v: {k: vv[k] for k in ("heldout_false_alarm_episodes", "heldout_minutes", "calibration",
                                                                       "scenarios", "score", "evaluation")}
                                               for v, vv in t["variants"].items()}
                                           | {"fault_free": t["fault_free"], "estimate": t["estimate"]}
                                           for o, t in table.items()})
    _write_json(out, "dfim_runs.json", {o: {v: vv["runs"] for v, vv in t["variants"].items()} for o, t in table.items()})
    _write_json(out, "dfim_minimal_detectable.json", mdf)
    _write_json(out, "dfim_validities.json", validity_cmp)
    # the chosen monitor file (absolute model path: DIR is anywhere)
    obs_cfg = _expanded_observer(observers_cfg[bo], base_dir)
    doc = md.monitor_document(obs_cfg, calibrated[(bo, bv)],
                              {"made_by": "dfim_fdi.reproduce", "observer": bo, "variant": bv, "quick": quick,
                               "calibration_seeds": [s for s, _ in st["calib"]],
                               "estimate_design_seeds": list(st["design_seeds"])},
                              estimate_tau=estimate_taus[bo])
    md.write_monitor(out / "dfim_monitor.yaml", doc, header="DFIM fault monitor chosen by `fdi-monitor reproduce seed000`")
    results["_runs"] = {"fault": fault_runs, "observed": observed, "calibrated": calibrated,
                        "observers": observers_cfg, "base_dir": base_dir}
    return results


def _expanded_observer(ocfg: Mapping[str, Any], base_dir: Path, relative_to: Path | None = None,
                       inline_model: bool = False) -> dict:
    """Observer section with K_P expanded (loadable by the observer's own from_config)."""
    obs = md.build_observer(ocfg, base_dir)
    cfg = dict(ocfg)
    if inline_model:
        cfg["model"] = obs.model.to_dict()
    if isinstance(cfg.get("gains"), Mapping):
        cfg["gains"] = {"method": cfg["gains"].get("method", ""),
                        "K_P": [k.tolist() for k in obs.gains.K_P], "K_I": obs.gains.K_I.tolist()}
    if relative_to is not None:
        for key in ("model", "gains"):
            if isinstance(cfg.get(key), str) and Path(cfg[key]).parent == relative_to:
                cfg[key] = Path(cfg[key]).name
    return cfg


def design_monitor(quick: bool = False, monitor_out: str | Path | None = None, processes: int | None = None,
                   out_dir: str | Path | None = None) -> dict[str, Any]:
    """Run the DFIM study and write the chosen monitor to ``monitor_out`` (default
    ``config/dfim_monitor.yaml`` next to the model, with paths relative to it)."""
    import tempfile

    out = Path(out_dir) if out_dir is not None else Path(tempfile.mkdtemp(prefix="dfim_monitor_"))
    out.mkdir(parents=True, exist_ok=True)
    res = dfim_study(out, quick=quick, processes=processes)
    base_dir = res["_runs"]["base_dir"]
    target = Path(monitor_out) if monitor_out is not None else base_dir / "dfim_monitor.yaml"
    ch = res["chosen"]
    same_dir = target.parent.resolve() == base_dir.resolve()
    model_dir = Path(ch["observer_config"]["model"]).parent.resolve()
    # a model outside the shipped config directory (the richer model made in DIR) is written
    # inline, so the monitor file is self-contained
    obs_cfg = _expanded_observer(ch["observer_config"], base_dir, relative_to=base_dir if same_dir else None,
                                 inline_model=model_dir != target.parent.resolve())
    doc = md.monitor_document(obs_cfg, ch["evaluation"], {"made_by": "dfim_fdi.monitor_design",
                                                          "observer": ch["observer"], "variant": ch["variant"],
                                                          "quick": quick}, estimate_tau=ch["estimate_tau"])
    md.write_monitor(target, doc, header="DFIM fault monitor, chosen by `fdi-monitor reproduce seed000 --out DIR`; "
                     "write it here with `python -m dfim_fdi.monitor_design --from DIR`")
    return {"monitor_file": str(target), "variant": f"{ch['observer']}/{ch['variant']}", "results": res}


# ------------------------------------------------------------------------------------------
# part 1: the published plant (observer area's study)
# ------------------------------------------------------------------------------------------
def published_plant_part(out: Path, quick: bool = False, log=print) -> dict[str, Any]:
    """docs/method.md §4 on the published six-model plant: the observer area's
    :func:`dfim_fdi.published_plant.published_plant_study` (table → ``d1_published_plant.json``)
    and figures of the fault estimates for step and sinusoid faults."""
    import inspect

    try:
        from dfim_fdi import published_plant as pp
    except ImportError as exc:  # pragma: no cover - depends on the observer area
        return {"status": "unavailable", "reason": str(exc)}
    kwargs = {}
    params = inspect.signature(pp.published_plant_study).parameters
    if quick and "duration" in params:
        kwargs.update(duration=60.0, t_eval=30.0)
    try:
        res = pp.published_plant_study(**kwargs)
    except NotImplementedError:
        return {"status": "unavailable", "reason": "dfim_fdi.published_plant.published_plant_study is not implemented yet"}
    _write_json(out, "d1_published_plant.json", res)
    table = {}
    for scen, rows in (res.get("classic") or {}).items():
        table[scen] = {d: (e.get("relative_rmse") if isinstance(e, Mapping) else e) for d, e in rows.items()}
    _write_json(out, "d1_relative_rmse.json", {"relative_rmse (RMSE/RMS f; speed, i_rd, i_rq)": table,
                                               "setup": res.get("setup")})
    figs = _plot_published(out, pp, res.get("designs") or {}, 60.0 if quick else 120.0)
    return {"status": "ok", "relative_rmse": table, "figures": figs}


def _plot_published(out: Path, pp, designs: Mapping[str, Any], duration: float) -> list[str]:
    """Fault estimates on the published plant (validities known), step and sinusoid faults,
    for the published gains (36) and the H2 design (Figures 9–11 of the paper in spirit)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from fdi_monitor.observers.pi_multiobserver import PIGains, PIMultiObserver

    obs_model = pp.published_models(validity=False)
    plant = pp.published_models(validity=True)
    t, u = pp.d1_input(duration)
    V = pp.plant_validities(plant, u)
    chosen = {k: v for k, v in designs.items() if k in ("published", "h2_wv10")}
    written = []
    for kind in ("step", "sinusoid"):
        f = pp.d1_faults(t, kind)
        y = pp.simulate_plant(plant, u, V, f)
        fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
        for j, ax in enumerate(axes):
            ax.plot(t, f[:, j], "k", lw=1.4, label="fault f")
        for name, d in chosen.items():
            g = PIGains.diagonal(d["K_P_diag"], d["K_I_diag"], method=name)
            obs = PIMultiObserver(obs_model, g, validity="given")
            obs.reset(u[0], y[0])
            b = obs.run_batch(u, y, V)
            for j, ax in enumerate(axes):
                ax.plot(t, b.f_hat[:, j], lw=0.8, label=f"f̂ ({name})")
        for j, ax in enumerate(axes):
            ax.set_ylabel(f"{md.CHANNELS[j]} (f units)")
            ax.grid(alpha=0.3)
        axes[0].legend(fontsize=7, ncol=3)
        axes[-1].set_xlabel("t (s)")
        fig.suptitle(f"Published six-model plant, {kind} sensor faults: fault estimates converge")
        fig.tight_layout()
        name = f"fig_d1_{kind}.png"
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        written.append(name)
    return written


# ------------------------------------------------------------------------------------------
# figures (part 3)
# ------------------------------------------------------------------------------------------
def _figures(out: Path, res: Mapping[str, Any]) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = res["_runs"]
    bo, bv = res["chosen"]["observer"], res["chosen"]["variant"]
    ev_cfg = res["chosen"]["evaluation"]
    fault_runs = runs["fault"]
    obs_b = runs["observed"][bo]["fault"]
    written = []

    def pick(name):
        for i, r in enumerate(fault_runs):
            if r["name"] == name:
                return i
        return None

    i_all, i_exp = pick("b10_all"), pick("experimental")
    units = md.UNITS
    # Fig. 6-8 analogue: measured outputs vs estimated outputs (all three faults)
    r, o = fault_runs[i_all], obs_b[i_all]
    t = r["t"]
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    for j, ax in enumerate(axes):
        ax.plot(t, r["y"][:, j], lw=0.6, label="measured y (with fault)")
        ax.plot(t, o["y_hat"][:, j], lw=0.6, label="estimated ŷ")
        ax.plot(t, r["y_true"][:, j], lw=0.6, alpha=0.7, label="true (fault-free sensor)")
        ax.set_ylabel(f"{md.CHANNELS[j]} ({units[j]})")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, ncol=3)
    axes[-1].set_xlabel("t (s)")
    fig.suptitle(f"DFIM, docs/method.md §4.8 sinusoidal faults on all sensors: outputs vs estimates ({bo})")
    fig.tight_layout()
    fig.savefig(out / "fig06_outputs_vs_estimates.png", dpi=110)
    plt.close(fig)
    written.append("fig06_outputs_vs_estimates.png")
    # Fig. 9-11 analogue: faults vs estimates M f̂
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    for j, ax in enumerate(axes):
        ax.plot(t, r["faults"][:, j], "k", lw=1.2, label="sensor fault")
        ax.plot(t, o["fault_signal"][:, j], lw=0.6, alpha=0.6, label="raw estimate M f̂")
        ax.plot(t, o["fault_estimate"][:, j], lw=0.9, label="reported estimate (low pass)")
        ax.set_ylabel(f"{md.CHANNELS[j]} ({units[j]})")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    axes[-1].set_xlabel("t (s)")
    fig.suptitle("DFIM: sensor faults and their estimates")
    fig.tight_layout()
    fig.savefig(out / "fig09_faults_vs_estimates.png", dpi=110)
    plt.close(fig)
    written.append("fig09_faults_vs_estimates.png")
    # residual evaluation vs threshold, and signature evolution (Fig. 12 analogue)
    for idx, tag in ((i_all, "b10_all"), (i_exp, "experimental")):
        r, o = fault_runs[idx], obs_b[idx]
        t = r["t"]
        ev = md.evaluate(ev_cfg, o["fault_signal"], r["u"], float(t[1] - t[0]))
        fig, axes = plt.subplots(4, 1, figsize=(9, 8.5), sharex=True)
        for j in range(3):
            ax = axes[j]
            ax.plot(t, ev["statistic"][:, j], lw=0.7, label="evaluation signal")
            ax.plot(t, ev["threshold"][:, j], "r", lw=0.7, label="threshold")
            ax.fill_between(t, 0, ev["threshold"][:, j].max() * 1.2, where=r["faults"][:, j] != 0,
                            color="0.85", step="mid", label="fault active")
            ax.set_ylabel(f"{md.CHANNELS[j]} ({units[j]})")
            ax.set_ylim(0, max(float(np.percentile(ev["statistic"][:, j], 99.9)), float(ev["threshold"][:, j].max())) * 1.3)
            ax.grid(alpha=0.3)
        axes[0].legend(fontsize=7, ncol=3)
        ax = axes[3]
        for j in range(3):
            ax.step(t, ev["isolated"][:, j] * 0.8 + j, where="post", lw=1.0, label=f"isolated: {md.CHANNELS[j]} fault")
            ax.step(t, (r["faults"][:, j] != 0) * 0.8 + j, where="post", lw=0.8, ls="--", color="k")
        ax.set_yticks([0.4, 1.4, 2.4], md.CHANNELS)
        ax.set_xlabel("t (s)")
        ax.set_title("signature evolution (solid: isolated, dashed: true fault window)", fontsize=9)
        fig.suptitle(f"Residual evaluation ({bv}) and isolation by Table 3 — {tag}")
        fig.tight_layout()
        name = f"fig12_evaluation_signature_{tag}.png"
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        written.append(name)
    # validities: membership vs adaptive on the all-faults run
    fig, axes = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True)
    oname_m = bo if bo.endswith("_membership") else bo.replace("_adaptive", "_membership")
    for ax, oname in zip(axes, (oname_m, oname_m.replace("_membership", "_adaptive"))):
        v = runs["observed"][oname]["fault"][i_all]["validities"]
        if v.size:
            ax.plot(fault_runs[i_all]["t"], v, lw=0.6)
        ax.set_ylabel("V_i")
        ax.set_title(oname, fontsize=9)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("t (s)")
    fig.tight_layout()
    fig.savefig(out / "fig_validities.png", dpi=110)
    plt.close(fig)
    written.append("fig_validities.png")
    return written


# ------------------------------------------------------------------------------------------
def load_bound_part(out: Path, quick: bool = False, processes: int | None = None, log=print) -> dict[str, Any]:
    """Writes ``dfim_load_bound.json`` (:mod:`dfim_fdi.load_bound`) and returns its summary:
    the analytic bound and the perfect-model oracle's best i_rd delay per safety factor."""
    from dfim_fdi import load_bound

    res = load_bound.load_bound_study(quick=quick, processes=processes)
    _write_json(out, "dfim_load_bound.json", res)
    best = {}
    for f in load_bound.FACTORS:
        row = load_bound.best_row(res["oracle_prbs_load"], f)
        best[str(f)] = None if row is None else {"delay_max_s": row["delay_max_s"], "lowpass_tau_s": row["lowpass_tau_s"]}
    summary = {"analytic_delay_bound_s": res["analytic"]["delay_bound_s"], "oracle_best_by_factor": best,
               "i_rd_over_i_rq_load_sensitivity": res["load_sensitivity"]["i_rd_over_i_rq"]}
    log(f"  analytic bound {summary['analytic_delay_bound_s']:.3f} s; perfect-model oracle, best max delay per "
        f"safety factor: " + ", ".join(f"{k}: {'-' if v is None else round(v['delay_max_s'], 3)} s"
                                      for k, v in best.items()))
    return summary


def main(out_dir: str | Path, quick: bool = False, processes: int | None = None,
         model: str | Path | None = None) -> int:
    """Regenerate every seed-000 table (JSON) and figure (PNG) in ``out_dir``."""
    _model_path(model)   # fail before any work if the model is missing
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    print(f"seed 000 reproduction → {out} (quick={quick})")
    print("part 1: published six-model plant (docs/method.md §4)")
    p1 = published_plant_part(out, quick)
    print(f"  {p1.get('status')}" + (f": {p1.get('reason')}" if p1.get("status") != "ok" else ""))
    print("part 2: nonlinear DFIM simulator, identified multi-model (docs/method.md §4.8, §4.10)")
    res = dfim_study(out, quick=quick, processes=processes, model=model)
    print("part 2b: how early any i_rd test can be under the unmeasured load (dfim_fdi.load_bound)")
    lb = load_bound_part(out, quick, processes)
    print("part 3: figures")
    figs = _figures(out, res)
    summary = {"elapsed_s": time.time() - t0, "quick": quick, "published_plant": p1.get("status"),
               "figures": figs, "headline": res["headline"], "references": res["references"],
               "i_rd_load_bound": lb}
    _write_json(out, "summary.json", summary)
    h = res["headline"]
    for label in ("b11_baseline", "chosen"):
        x = h[label]
        print(f"  {label:13s} {x['observer']}/{x['variant']}: FA {x['heldout_false_alarm_episodes']} in "
              f"{x['heldout_minutes']:.0f} min; delays {_r(x['delay_max_s'], 2)} s; "
              f"min detectable {_r(x['minimal_detectable'])}; "
              f"NRMSE raw M f̂ {_r(x['fault_nrmse_single'])}, reported {_r(x['fault_nrmse_reported_single'])} "
              f"(estimate τ {x['estimate_lowpass_tau']} s)")
    print(f"done in {time.time() - t0:.1f} s")
    return 0
