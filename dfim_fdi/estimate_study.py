"""The DFIM's reported fault estimate: what the residual's jumps show, what any causal
estimate can reach, and the jump-tracking estimate's parameters (docs/detection.md §3).

Three steps, on records of the field-robustness conditions (:mod:`dfim_fdi.robustness`; steps
1×, 2×, 5×, 0.5 s pulses 1×, 2×, 5×, drifts to 5×, fault-free):

1. :func:`edge_snr` — at a sensor fault's edge the measurement jumps in one sample.  How far
   above the per-sample noise is the jump, in the first difference of the observer's residual
   ``Δr`` (what :class:`~fdi_monitor.evaluation.jump_estimate.JumpTrackingEstimate` reads) and
   in the one-step innovation ``e(k) = y(k) − Σ_i V_i (A_i y(k−1) + B_i u(k−1) + D_i)`` of the
   multi-model driven by the measurement (the best one-step predictor the model gives)?
2. :func:`oracle_bounds` — estimates that are *told* the true edge times: the mean of the
   residual since the edge (``segment mean``), the one-sample jump of ``r`` or ``e`` at the edge,
   a causal least-squares line for drifts; and the load-induced part of the residual (its
   fault-free low-passed RMS over a fault's RMS).  No causal estimate that must also find the
   edges does better than these on the same records.
3. :func:`choose` — the ``estimate: {kind: jump, ...}`` parameters per channel on *design*
   seeds (:data:`DESIGN_SEEDS`), and :func:`score` — the chosen section against the shipped
   one on *scoring* seeds (:data:`SCORING_SEEDS`), with the fault-free records' levels compared
   sample for sample (the estimate must not change an alarm).

With ``--fallback-only`` the segment model is held at :data:`JUMP_WITHOUT_FALLBACK` and only
the fallback to the previous low pass (its fit-error window, threshold and latch) is chosen;
the scores then put the previous low pass, the jump estimate without the fallback and the
chosen section side by side.

Command line: ``python -m dfim_fdi.estimate_study [--design-seeds ..] [--scoring-seeds ..]
[--quick] [--fallback-only] [--out DIR]``.
"""
from __future__ import annotations

import argparse
import itertools
import json
import math
import time
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from fdi_monitor import metrics

from . import monitor_design as md
from . import robustness as rb

__all__ = ["DESIGN_SEEDS", "SCORING_SEEDS", "GRID", "BASELINE", "JUMP_WITHOUT_FALLBACK", "study_conditions", "simulate", "observe", "edge_snr",
           "oracle_bounds", "innovation_detector", "choose", "score", "main"]

DESIGN_SEEDS = tuple(range(2010, 2020))    # choosing the estimate's parameters only
SCORING_SEEDS = tuple(range(2110, 2120))   # scoring only
MONITOR = Path(__file__).resolve().parent.parent / "config" / "dfim_monitor.yaml"
SETTLE = 1.0                               # s after onset not scored for persistent faults (as rb.score_run)
# per-channel grid of the jump-tracking estimate (thresholds in multiples of 5× the MDF)
GRID = {"lookback": (0.3, 1.0), "blend": (0.05, 0.3), "line_threshold_5x": (0.1, 0.3, math.inf),
        "line_min": (0.5, 2.0), "idle_tau": (None,), "track_tau": (0.05, 0.2),
        "track_threshold_5x": (0.5, 1.0, 2.0, math.inf),
        "fallback_window": (0.3, 1.0, 3.0), "fallback_threshold_5x": (0.5, 0.6, 0.75, 1.0, math.inf),
        "fallback_latch": (False, True)}
_GRID_KEYS = ("lookback", "blend", "line_threshold_5x", "line_min", "idle_tau", "track_tau", "track_threshold_5x",
              "fallback_window", "fallback_threshold_5x", "fallback_latch")
# the segment model's settings that ``choose(fixed=...)`` keeps (all but the fallback's two)
_MODEL_KEYS = _GRID_KEYS[:7]
# what the parameters are chosen for: mean NRMSE over these conditions (per channel)
# the estimate the DFIM monitor reported before (a plain low pass chosen on seeds 400-402,
# docs/seed000.md): what the scores compare with
BASELINE = {"lowpass_tau": [0.05, 0.2, 0.02]}
# the jump estimate as shipped before the fallback (chosen on the design seeds without it)
JUMP_WITHOUT_FALLBACK = {"kind": "jump", "lookback": [1.0, 0.3, 0.3], "hold": 0.0, "blend": 0.05, "memory": 0.0,
                         "resume_tolerance": 0.0, "line_threshold": [0.24, math.inf, math.inf],
                         "line_min": [2.0, 0.5, 0.5], "idle_tau": None, "track_tau": 0.2,
                         "track_threshold": [1.2, 1.1, 0.55]}
OBJECTIVE = ("step {ch} 5x", "drift {ch} to 5x", "pulses {ch} 5x", "step {ch} 2x", "sinusoid {ch}")


def study_conditions() -> list[dict]:
    """The robustness matrix's single-channel steps, pulses, drifts and its fault-free
    calibrated-range condition, plus 0.5 s pulses at 1× and 2× the minimal detectable size and
    each channel's sinusoid of the reproduction (docs/method.md §4.8 amplitude and frequency)."""
    base = [c for c in rb.conditions() if c["kind"] in ("step", "pulses", "drift", "fault_free")
            and "noise" not in c["name"] and "load" not in c["name"] and "260" not in c["name"]]
    extra = []
    template = next(c for c in base if c["kind"] == "pulses")
    for j, ch in enumerate(rb.CHANNELS):
        for k in (1.0, 2.0):
            extra.append(dict(template, name=f"pulses {ch} {k:g}x", faults={ch: {
                "type": "intermittent", "amplitude": k * rb.MDF[j], "period": rb.PULSE_PERIOD,
                "duty": rb.PULSE_WIDTH / rb.PULSE_PERIOD, "start": rb.ONSET, "end": rb.FAULT_END}}))
        extra.append(dict(template, name=f"sinusoid {ch}", kind="sinusoid", persistent=True, faults={ch: {
            "type": "sinusoid", "amplitude": md.B10_AMPLITUDES[j], "frequency_hz": md.B10_FREQUENCIES[j],
            "start": rb.ONSET, "end": rb.FAULT_END}}))
    return base + extra


def simulate(seeds: Sequence[int], conds: Sequence[Mapping] | None = None, processes: int | None = None) -> list[dict]:
    """Records of ``conds`` (default :func:`study_conditions`) × ``seeds``; each carries its
    condition (``cond``)."""
    conds = list(study_conditions() if conds is None else conds)
    jobs = [dict(c, seed=int(s)) for c in conds for s in seeds]
    runs = rb.simulate_many(jobs, processes)
    for job, run in zip(jobs, runs):
        run["cond"] = job
    return runs


def _one_step_innovation(model, U: np.ndarray, Y: np.ndarray, V: np.ndarray) -> np.ndarray:
    """``e(k) = y(k) − Σ_i V_i(k) C_i (A_i C_i⁻¹ y(k−1) + B_i u(k−1) + D_i)`` (``e(0) = 0``)."""
    E = np.zeros_like(Y)
    pred = np.zeros((Y.shape[0] - 1, Y.shape[1]))
    for i, lm in enumerate(model.models):
        x_prev = np.linalg.solve(lm.C, Y[:-1].T).T
        pred += V[1:, i:i + 1] * ((x_prev @ lm.A.T + U[:-1] @ lm.B.T + lm.D) @ lm.C.T)
    E[1:] = Y[1:] - pred
    return E


def observe(monitor, runs: Sequence[Mapping]) -> list[dict]:
    """The monitor's batch path on each record (warm start as :func:`dfim_fdi.robustness.monitor_run`):
    fault signal, residual, detections, level, reported estimate, and the one-step innovation."""
    out = []
    for run in runs:
        monitor.reset(run["u"][0], run["y"][0])
        mb = monitor.run_batch(run["t"], run["u"], run["y"])
        out.append({"fault_signal": np.asarray(mb.fault_signal), "residual": np.asarray(mb.residual),
                    "detected": np.asarray(mb.detected), "level": np.asarray(mb.level),
                    "estimate": np.asarray(mb.fault_estimate),
                    "innovation": _one_step_innovation(monitor.observer.model, run["u"], run["y"],
                                                       np.asarray(mb.validities))})
    return out


def _faulted(run) -> int | None:
    ch = np.flatnonzero((run["faults"] != 0).any(axis=0))
    return None if ch.size == 0 else int(ch[0])


def _mask(run, j: int) -> np.ndarray:
    t, f = run["t"], run["faults"][:, j]
    win = metrics.fault_windows(f != 0, t)
    if run["cond"]["kind"] == "pulses":
        return (t >= win[0][0]) & (t <= win[-1][1])
    return (f != 0) & (t >= win[0][0] + SETTLE)


def _nrmse(f, e, m) -> float:
    return float(metrics.fault_estimate_nrmse(f[m], e[m])[0])


def edge_snr(runs: Sequence[Mapping], obs: Sequence[Mapping]) -> dict[str, Any]:
    """Per channel: fault-free per-sample std of ``r``, ``Δr`` and ``e``; mean |jump| at the
    edges of the 5× steps and pulses in ``Δr`` and ``e``; their ratios (the per-sample SNR)."""
    ff = [o for r, o in zip(runs, obs) if r["cond"]["kind"] == "fault_free"]
    sel = [r["t"] > rb.SKIP for r in runs if r["cond"]["kind"] == "fault_free"]
    std_r = np.mean([o["residual"][s].std(0) for o, s in zip(ff, sel)], axis=0)
    std_dr = np.mean([np.diff(o["residual"], axis=0)[s[1:]].std(0) for o, s in zip(ff, sel)], axis=0)
    std_e = np.mean([o["innovation"][s].std(0) for o, s in zip(ff, sel)], axis=0)
    jump_dr, jump_e = [[] for _ in rb.CHANNELS], [[] for _ in rb.CHANNELS]
    for run, o in zip(runs, obs):
        j = _faulted(run)
        if j is None or "5x" not in run["cond"]["name"] or run["cond"]["kind"] not in ("step", "pulses"):
            continue
        edges = np.flatnonzero(np.diff(run["faults"][:, j]) != 0) + 1
        jump_dr[j] += [abs(o["residual"][k, j] - o["residual"][k - 1, j]) for k in edges]
        jump_e[j] += [abs(o["innovation"][k, j]) for k in edges]
    jdr = np.array([np.mean(v) if v else np.nan for v in jump_dr])
    je = np.array([np.mean(v) if v else np.nan for v in jump_e])
    return {"channels": list(rb.CHANNELS), "size_5x": [5 * m for m in rb.MDF],
            "std_residual": std_r.tolist(), "std_diff_residual": std_dr.tolist(), "std_innovation": std_e.tolist(),
            "edge_jump_diff_residual": jdr.tolist(), "edge_jump_innovation": je.tolist(),
            "snr_diff_residual": (jdr / std_dr).tolist(), "snr_innovation": (je / std_e).tolist()}


def oracle_bounds(runs: Sequence[Mapping], obs: Sequence[Mapping], load_tau: float = 1.0) -> dict[str, dict]:
    """Per condition, the mean NRMSE of estimates told the true edges (module docstring):
    ``segment_mean``, ``edge_jump_residual`` / ``edge_jump_innovation`` (steps, pulses),
    ``line_fit_<W>s`` (drifts), with the ``shipped`` estimate beside them; and the fault-free
    ``load_part``: RMS of ``LPF_{load_tau}(r)`` over the RMS of the condition's fault."""
    from fdi_monitor.evaluation import FaultEstimateFilter

    ff = [o["residual"] for r, o in zip(runs, obs) if r["cond"]["kind"] == "fault_free"]
    ts = float(runs[0]["t"][1] - runs[0]["t"][0])
    lp = [FaultEstimateFilter(3, ts, load_tau).batch(r)[int(rb.SKIP / ts):] for r in ff]
    rms_load = np.sqrt(np.mean(np.concatenate(lp) ** 2, axis=0)) if lp else np.full(3, np.nan)
    rows: dict[str, list] = {}
    for run, o in zip(runs, obs):
        j = _faulted(run)
        if j is None:
            continue
        f, R, E, m = run["faults"][:, j], o["residual"][:, j], o["innovation"][:, j], _mask(run, j)
        row = {"shipped": _nrmse(f, o["estimate"][:, j], m)}
        edges = list(np.flatnonzero(np.diff(f) != 0) + 1) + [f.size]
        if run["cond"]["kind"] in ("step", "pulses"):
            seg, jr, je = np.zeros_like(f), np.zeros_like(f), np.zeros_like(f)
            for a, b in zip(edges[:-1], edges[1:]):
                if f[a] != 0:
                    seg[a:b] = np.cumsum(R[a:b]) / np.arange(1, b - a + 1)
                    jr[a:b] = R[a] - R[a - 1]
                    je[a:b] = E[a]
            row.update(segment_mean=_nrmse(f, seg, m), edge_jump_residual=_nrmse(f, jr, m),
                       edge_jump_innovation=_nrmse(f, je, m))
        elif run["cond"]["kind"] == "drift":
            k0, k1 = edges[0], int(np.flatnonzero(f != 0)[-1]) + 1
            for w in (1.0, 4.0):
                n, est = int(round(w / ts)), np.zeros_like(f)
                for k in range(k0 + 10, k1, 10):        # refit every 10 samples, hold in between
                    a = max(k0, k - n)
                    b, c = np.polyfit(np.arange(a, k + 1) - k, R[a:k + 1], 1)
                    step = min(10, k1 - k)
                    est[k:k + step] = c + b * np.arange(step)
                row[f"line_fit_{w:g}s"] = _nrmse(f, est, m)
        rms_f = float(np.sqrt(np.mean(f[m] ** 2)))
        row["load_part"] = float(rms_load[j] / rms_f) if rms_f > 0 else None
        rows.setdefault(run["cond"]["name"], []).append(row)
    return {name: {k: float(np.mean([r[k] for r in rs])) for k in rs[0] if rs[0][k] is not None}
            for name, rs in rows.items()}


def innovation_detector(runs: Sequence[Mapping], obs: Sequence[Mapping], channel: int = 1, h: float = 6.0,
                        input_jump: float = 0.3, blank: int = 10, snap: float = 0.5) -> dict[str, Any]:
    """An edge detector on the one-step innovation alone, with detection (not told the edges):
    ``|e(k)| > h σ_e`` adds ``e(k)`` to the estimate (``0`` when that returns it to within
    ``snap`` of zero), except within ``blank`` samples after an input jump ``|Δu| > input_jump``
    (where the innovation's outliers are).  Returns the fault-free false edges (and the same
    without blanking) and the mean NRMSE per condition of ``channel``."""
    ff = [(r, o) for r, o in zip(runs, obs) if r["cond"]["kind"] == "fault_free"]
    sigma = float(np.mean([o["innovation"][r["t"] > rb.SKIP, channel].std() for r, o in ff]))

    def run_one(r, o, use_blank):
        e = o["innovation"][:, channel].copy()
        if use_blank:
            jumps = np.r_[0.0, (np.abs(np.diff(r["u"][:, 0])) > input_jump).astype(float)]
            e[np.convolve(jumps, np.ones(blank + 1))[:e.size] > 0] = 0.0
        lev, out, edges = 0.0, np.zeros_like(e), 0
        for k in np.flatnonzero(np.abs(e) > h * sigma):
            new = lev + e[k]
            lev = 0.0 if abs(new) < snap * abs(lev) else new
            out[k:] = lev
            edges += 1
        return out, edges

    res: dict[str, list] = {}
    false_edges = {True: 0, False: 0}
    for r, o in zip(runs, obs):
        if r["cond"]["kind"] == "fault_free":
            for b in (True, False):
                false_edges[b] += run_one(r, o, b)[1]
        elif _faulted(r) == channel:
            est, _ = run_one(r, o, True)
            res.setdefault(r["cond"]["name"], []).append(_nrmse(r["faults"][:, channel], est, _mask(r, channel)))
    minutes = sum(float(r["t"][-1] - r["t"][0]) for r, _ in ff) / 60.0
    return {"channel": rb.CHANNELS[channel], "sigma": sigma, "fault_free_minutes": minutes,
            "false_edges": false_edges[True], "false_edges_without_blanking": false_edges[False],
            "nrmse": {k: float(np.mean(v)) for k, v in res.items()}}


def _cases(runs, obs, j: int):
    for run, o in zip(runs, obs):
        if _faulted(run) == j:
            sl = slice(j, j + 1)
            yield (run["cond"]["name"], np.ascontiguousarray(o["fault_signal"][:, sl]),
                   np.ascontiguousarray(o["residual"][:, sl]), np.ascontiguousarray(o["detected"][:, sl]),
                   run["faults"][:, j], _mask(run, j), _nrmse(run["faults"][:, j], o["estimate"][:, j], _mask(run, j)))


def _params(j: int, combo: tuple) -> dict:
    lookback, blend, z5, line_min, idle_tau, track_tau, h5, window, hb5, latch = combo
    return {"lookback": lookback, "blend": blend, "line_threshold": z5 * 5 * rb.MDF[j], "line_min": line_min,
            "idle_tau": idle_tau, "track_tau": track_tau, "track_threshold": h5 * 5 * rb.MDF[j],
            "fallback_tau": BASELINE["lowpass_tau"][j], "fallback_window": window,
            "fallback_threshold": hb5 * 5 * rb.MDF[j], "fallback_latch": latch}


def _channel_value(section: Mapping[str, Any], key: str, j: int):
    v = section.get(key)
    return v[j] if isinstance(v, (list, tuple)) else v


def _fixed_axes(section: Mapping[str, Any], j: int) -> dict:
    """The grid axes of :data:`_MODEL_KEYS` held at channel ``j``'s values of a jump section."""
    size5 = 5 * rb.MDF[j]
    out = {}
    for key in _MODEL_KEYS:
        name = key[:-3] if key.endswith("_5x") else key
        v = _channel_value(section, name, j)
        out[key] = (v / size5 if key.endswith("_5x") and v is not None else v,)
    return out


def choose(runs: Sequence[Mapping], obs: Sequence[Mapping], grid: Mapping[str, Sequence] = GRID,
           sample_time: float = 0.001, log=print, fixed: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Per channel, the grid point minimising the mean NRMSE over :data:`OBJECTIVE` on the
    (design) records; returns the ``estimate`` section and the per-channel table.  With
    ``fixed`` (a ``kind: jump`` section), the segment model's settings are held at its values
    and only the fallback's window and threshold are chosen.  The fallback's low pass is the
    previous low pass (:data:`BASELINE`)."""
    from fdi_monitor.evaluation.jump_estimate import JumpTrackingEstimate

    best, table = [], []
    for j, ch in enumerate(rb.CHANNELS):
        axes = dict(grid, **(_fixed_axes(fixed, j) if fixed is not None else {}))
        combos = list(itertools.product(*(axes[k] for k in _GRID_KEYS)))
        names = {o.format(ch=ch) for o in OBJECTIVE}
        cases = [c for c in _cases(runs, obs, j) if c[0] in names]
        if not cases:
            raise ValueError(f"choose: no design record of {sorted(names)} for channel {ch}")
        names = {c[0] for c in cases}
        scored = []
        for combo in combos:
            kw = _params(j, combo)
            vals: dict[str, list] = {}
            for name, X, R, D, f, m, _ in cases:
                e = JumpTrackingEstimate(1, sample_time, **kw).batch(X, R, D)[:, 0]
                vals.setdefault(name, []).append(_nrmse(f, e, m))
            scored.append((float(np.mean([np.mean(v) for v in vals.values()])), combo))
        scored.sort(key=lambda s: s[0])
        obj, combo = scored[0]
        shipped = float(np.mean([np.mean([c[6] for c in cases if c[0] == n]) for n in names]))
        best.append(_params(j, combo))
        table.append({"channel": ch, "objective": obj, "shipped_objective": shipped, **best[-1]})
        log(f"  {ch}: objective {obj:.3f} (shipped {shipped:.3f}) with {best[-1]}")
    section: dict[str, Any] = {"kind": "jump"}
    for key in ("lookback", "hold", "blend", "memory", "resume_tolerance", "line_threshold", "line_min", "idle_tau",
                "track_tau", "track_threshold", "fallback_tau", "fallback_window", "fallback_threshold",
                "fallback_latch"):
        if key in ("hold", "memory", "resume_tolerance"):
            section[key] = 0.0      # the detections' latch already bridges the flag's gaps
            continue
        if key == "fallback_latch":     # one for all channels: the majority's
            section[key] = sum(bool(b[key]) for b in best) > len(best) / 2
            continue
        vals = [b[key] for b in best]
        section[key] = None if all(v is None for v in vals) else [0.0 if v is None else float(v) for v in vals]
    if section["idle_tau"] is not None and any(b["idle_tau"] is None for b in best):
        # one idle mode for all channels: the majority's
        section["idle_tau"] = None if sum(b["idle_tau"] is None for b in best) > 1 else section["idle_tau"]
    return {"estimate": section, "table": table}


def score(monitor_doc: Mapping[str, Any], section: Mapping[str, Any], runs: Sequence[Mapping],
          base_dir: Path, baseline: Mapping[str, Any] = BASELINE,
          others: Mapping[str, Mapping[str, Any]] | None = None) -> dict[str, Any]:
    """The monitor file with ``section`` as its ``estimate`` (``jump``) against the same file
    with ``baseline`` as its ``estimate`` (``shipped``) and with each of ``others`` (by name), on
    ``runs``: per condition the mean NRMSE of each, and how many levels differ from the
    baseline's (the estimate must not change any)."""
    from fdi_monitor.monitor import monitor_from_config

    sections = {"shipped": baseline, "jump": section, **dict(others or {})}
    monitors = {k: monitor_from_config(dict(monitor_doc, estimate=dict(v)), base_dir) for k, v in sections.items()}
    rows: dict[str, dict[str, list]] = {}
    level_diff = 0
    ff_rms = []
    for run in runs:
        res = {k: observe(mon, [run])[0] for k, mon in monitors.items()}
        level_diff += sum(int(np.count_nonzero(res["shipped"]["level"] != o["level"])) for o in res.values())
        j = _faulted(run)
        if j is None:
            ff_rms.append(np.sqrt(np.mean(res["jump"]["estimate"][run["t"] > rb.SKIP] ** 2, axis=0))
                          / (5 * np.array(rb.MDF)))
            continue
        f, m = run["faults"][:, j], _mask(run, j)
        row = rows.setdefault(run["cond"]["name"], {})
        for k, o in res.items():
            row.setdefault(k, []).append(_nrmse(f, o["estimate"][:, j], m))
    return {"conditions": {name: {k: float(np.mean(v)) for k, v in row.items()} for name, row in rows.items()},
            "levels_differing": level_diff,
            "fault_free_estimate_rms_over_5x": np.mean(ff_rms, axis=0).tolist() if ff_rms else None}


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m dfim_fdi.estimate_study", description=__doc__.split("\n")[0])
    ap.add_argument("--monitor", default=str(MONITOR), help="monitor file (default: the shipped DFIM one)")
    ap.add_argument("--design-seeds", default=",".join(map(str, DESIGN_SEEDS)))
    ap.add_argument("--scoring-seeds", default=",".join(map(str, SCORING_SEEDS)))
    ap.add_argument("--quick", action="store_true", help="a reduced grid (lookback 1.0, line minimum 2 s)")
    ap.add_argument("--fallback-only", action="store_true",
                    help="hold the segment model at JUMP_WITHOUT_FALLBACK and choose only the fallback's "
                         "window and threshold")
    ap.add_argument("--out", default=None, help="directory for study.json")
    args = ap.parse_args(argv)
    from fdi_monitor.monitor import monitor_from_config
    from fdi_monitor.yamlsafe import safe_load_yaml

    path = Path(args.monitor)
    design = [int(s) for s in args.design_seeds.split(",")]
    scoring = [int(s) for s in args.scoring_seeds.split(",")]
    if set(design) & set(scoring):
        raise SystemExit("design and scoring seeds must not meet")
    t0 = time.time()
    doc = safe_load_yaml(path, "monitor file")
    mon = monitor_from_config(dict(doc, estimate=dict(BASELINE)), path.parent)   # "shipped" = the baseline
    runs = simulate(design)
    obs = observe(mon, runs)
    print(f"design records: {len(runs)} (seeds {design[0]}–{design[-1]}), {time.time() - t0:.0f} s")
    snr = edge_snr(runs, obs)
    print("edge SNR per sample (5x jump / fault-free std):")
    for j, ch in enumerate(rb.CHANNELS):
        print(f"  {ch:6s} std r {snr['std_residual'][j]:.3f}  std Δr {snr['std_diff_residual'][j]:.3f}  "
              f"std e {snr['std_innovation'][j]:.3f}  |jump| Δr {snr['edge_jump_diff_residual'][j]:.3f}  "
              f"e {snr['edge_jump_innovation'][j]:.3f}  SNR Δr {snr['snr_diff_residual'][j]:.1f}  "
              f"e {snr['snr_innovation'][j]:.1f}")
    det = innovation_detector(runs, obs)
    print(f"innovation edge detector on {det['channel']} (6σ, σ = {det['sigma']:.3f}): fault-free false edges "
          f"{det['false_edges']} ({det['false_edges_without_blanking']} without blanking input jumps) in "
          f"{det['fault_free_minutes']:.0f} min; NRMSE " + ", ".join(f"{k} {v:.3f}" for k, v in det["nrmse"].items()))
    bounds = oracle_bounds(runs, obs)
    print("estimates told the true edges (mean NRMSE; shipped = the baseline low pass; load_part = fault-free "
          "RMS of LPF_1s(r) / RMS f):")
    for name, row in bounds.items():
        print(f"  {name:22s} " + "  ".join(f"{k} {v:.3f}" for k, v in row.items()))
    grid = dict(GRID, lookback=(1.0,), line_min=(2.0,)) if args.quick else GRID
    chosen = choose(runs, obs, grid, fixed=JUMP_WITHOUT_FALLBACK if args.fallback_only else None)
    print("chosen section:", json.dumps(chosen["estimate"]))
    del runs, obs
    score_runs = simulate(scoring)
    sc = score(doc, chosen["estimate"], score_runs, path.parent, others={"no_fallback": JUMP_WITHOUT_FALLBACK})
    print(f"scoring seeds {scoring[0]}–{scoring[-1]}: mean NRMSE low pass {BASELINE['lowpass_tau']} / jump "
          "without the fallback / chosen")
    for name, v in sc["conditions"].items():
        print(f"  {name:22s} {v['shipped']:.3f} / {v['no_fallback']:.3f} / {v['jump']:.3f}")
    print(f"  levels differing (every record, fault-free included): {sc['levels_differing']}; fault-free "
          f"estimate RMS / 5x size: {np.round(sc['fault_free_estimate_rms_over_5x'], 3).tolist()}")
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "study.json").write_text(json.dumps({"design_seeds": design, "scoring_seeds": scoring,
                                                    "edge_snr": snr, "innovation_detector": det,
                                                    "oracle_bounds": bounds, "chosen": chosen,
                                                    "score": sc}, indent=1, default=float))
    print(f"total {time.time() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
