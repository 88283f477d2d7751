"""Evaluation and report of a monitored run, from bags (``fdi-monitor evaluate|report``).

:func:`evaluate_bag` reads the simulator's truth topics (true faults per channel) and the
observer's outputs (fault estimate topic and ``/diagnostics``) — from one recorded bag, or
the truth from the recorded bag and the outputs from a replay's output bag — and computes,
per fault channel, with the evaluation layer's metrics (:mod:`fdi_monitor.metrics`):

* ``detection_delay_s`` — mean over the channel's fault windows of the time from onset to
  the first detection within ``[onset, end + grace_s]`` (``null`` if every window is missed);
* ``false_alarms`` — alarm episodes of the channel outside its fault windows (+ grace);
* ``missed_detections`` — fault windows with no detection;
* ``isolation_accuracy`` — during the channel's fault windows, the fraction of samples with
  an isolation decision whose isolated set equals the set of active faults;
* ``estimate_nrmse`` — ``sqrt(Σ(f − f̂)²/Σ f²)`` of the fault estimate over the windows.

Detection flags per sample come from ``/diagnostics``: the observer publishes a status at
once whenever a channel's ``detected`` flag, ``isolated`` flag or level changes, so holding
the last published value reproduces the per-sample flags exactly.  STALE statuses (live
only, published on silence) are ignored.

:func:`write_report` draws the figures (outputs vs estimates, fault estimates vs truth,
evaluated residuals vs thresholds, flags timeline) and writes ``report.md``.
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from fdi_monitor.pipeline.status import STALE

__all__ = ["evaluate_bag", "write_report", "load_run", "summary_table", "RunData"]


def _presets(plant: str) -> tuple[dict, dict, Any]:
    """Simulator and observer parameters of a registered plant, and its spec."""
    from fdi_monitor.pipeline.simulation import preset_parameters as simulator_parameters
    from fdi_monitor.pipeline import preset_parameters
    from fdi_monitor.plants import get_plant

    return simulator_parameters(plant), preset_parameters(plant), get_plant(plant)


class RunData:
    """Arrays of one monitored run, aligned on the truth stamps.

    Attributes: ``t`` (K,) s; ``channels``; ``fault_true``, ``fault_est``, ``evaluation``,
    ``threshold`` (K, l) topic units (NaN where the observer gave no output); ``detected``,
    ``isolated`` (K, l) bool; ``level`` (K, l) int (−1 before the first status);
    ``y``, ``y_hat``, ``y_true`` (K, p); ``diag_counts`` the last status counters.
    """


def _read(bag, topics: set, topic: str, paths: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """Stamps (ns) and the fields ``paths`` of every message of ``topic`` (none if absent).

    The bag layer's column reader (a codec generated from the bag's message definitions): the
    report only reads, so it needs none of the replay's per-message judging of bad input."""
    from fdi_monitor.bag import read_columns

    if topic not in topics:
        return np.zeros(0, np.int64), np.zeros((0, len(paths)))
    c = read_columns(bag, topic, paths)
    return c.stamp_ns, c.values


def _align(t_ref: np.ndarray, t: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Values of ``(t, v)`` at the stamps ``t_ref`` (exact match), NaN elsewhere."""
    out = np.full((t_ref.size, v.shape[1] if v.ndim == 2 else 1), np.nan)
    if t.size == 0:
        return out
    order = np.argsort(t, kind="stable")
    t, v = t[order], v[order]
    idx = np.searchsorted(t, t_ref)
    idx_c = np.clip(idx, 0, t.size - 1)
    hit = t[idx_c] == t_ref
    out[hit] = v[idx_c[hit]]
    return out


def load_run(bag: str | Path, plant: str, outputs_bag: str | Path | None = None,
             observer_params: dict | None = None) -> RunData:
    """Read truth, measurements and observer outputs of a run (see the module docstring)."""
    from fdi_monitor.bag import BagReader
    from fdi_monitor.pipeline.status import from_msg
    from fdi_monitor.replay import decode

    sim, obs, spec = _presets(plant)
    obs.update(observer_params or {})
    vec = ["vector.x", "vector.y", "vector.z"]
    rec = set(BagReader(bag).topics)
    if sim["truth_fault_topic"] not in rec:
        raise ValueError(f"evaluate: bag {bag} has no truth topic {sim['truth_fault_topic']} "
                         f"(topics: {sorted(rec)})")
    t_ns, F = _read(bag, rec, sim["truth_fault_topic"], vec)
    _, Yt = (_read(bag, rec, sim["truth_output_topic"], vec) if sim["truth_output_topic"] in rec
             else (t_ns, np.full((t_ns.size, 3), np.nan)))
    ty, Y = (_read(bag, rec, obs["measurement_topic"], list(obs["measurement_fields"]))
             if obs["measurement_topic"] in rec else (t_ns, np.full((t_ns.size, 3), np.nan)))
    out_bag = outputs_bag if outputs_bag is not None else bag
    out_reader = BagReader(out_bag)
    out = set(out_reader.topics)
    for key in ("fault_topic", "diagnostics_topic"):
        if obs[key] not in out:
            raise ValueError(f"evaluate: bag {out_bag} has no observer topic {obs[key]} "
                             f"(topics: {sorted(out)})")
    tf, Fh = _read(out_bag, out, obs["fault_topic"], vec)
    te, Ev = _read(out_bag, out, obs["evaluation_topic"], vec) if obs["evaluation_topic"] in out \
        else (tf, np.full_like(Fh, np.nan))
    th, Yh = _read(out_bag, out, obs["estimate_topic"], vec) if obs["estimate_topic"] in out \
        else (tf, np.full_like(Fh, np.nan))
    diags = [from_msg(decode(r.type, r.data)) for r in out_reader.records([obs["diagnostics_topic"]])]
    # keep only this observer's statuses, in stamp order; STALE ones describe silence, not data
    n_ch = len(obs["fault_units"])
    chan_names: list[str] = []
    ds_t, ds_det, ds_iso, ds_lvl, ds_thr = [], [], [], [], []
    last_counts: dict[str, int | float] = {}
    counts_stamp = None
    for stamp, recs in diags:
        recs = [r for r in recs if r.hardware_id == obs["plant"]]
        if len(recs) != n_ch or any(r.level == STALE for r in recs):
            continue
        if not chan_names:
            chan_names = [r.name.split(": ", 1)[-1] for r in recs]
        ds_t.append(stamp)
        ds_det.append([r.value("detected") == "true" for r in recs])
        ds_iso.append([r.value("isolated") == "true" for r in recs])
        ds_lvl.append([r.level for r in recs])
        thr = []
        for r in recs:
            v = next((val for k, val in r.values if k.startswith("threshold")), None)
            thr.append(float(v) if v is not None else np.nan)
        ds_thr.append(thr)
        last_counts = {k: _number(v) for k, v in recs[0].values
                       if k in ("accepted", "rejected", "gaps", "missing_samples", "reinitialised")}
        counts_stamp = stamp
    order = np.argsort(t_ns, kind="stable")
    t_ns, F, Yt = t_ns[order], F[order], Yt[order]
    run = RunData()
    run.t_ns = t_ns
    run.t = t_ns * 1e-9
    run.channels = tuple(chan_names) if chan_names else tuple(spec.channels)
    l = len(run.channels)
    run.fault_true = F[:, :l]
    run.fault_est = _align(t_ns, tf, Fh)[:, :l]
    run.evaluation = _align(t_ns, te, Ev)[:, :l]
    run.y_hat = _align(t_ns, th, Yh)
    run.y = _align(t_ns, ty, Y)
    run.y_true = Yt
    # step-hold of the status flags onto the truth stamps
    ds_t = np.array(ds_t, dtype=np.int64)
    o = np.argsort(ds_t, kind="stable")
    idx = np.searchsorted(ds_t[o], t_ns, side="right") - 1
    valid = idx >= 0
    def hold(rows, dtype, fill):
        arr = np.array(rows, dtype=dtype).reshape(-1, l)[o] if rows else np.zeros((0, l), dtype)
        res = np.full((t_ns.size, l), fill, dtype=dtype)
        res[valid] = arr[idx[valid]]
        return res
    run.detected = hold(ds_det, bool, False)
    run.isolated = hold(ds_iso, bool, False)
    run.level = hold(ds_lvl, int, -1)
    run.threshold = hold(ds_thr, float, np.nan)
    run.has_output = ~np.isnan(run.fault_est).any(axis=1)
    run.diag_counts = last_counts
    run.diag_counts_t = None if counts_stamp is None else counts_stamp * 1e-9
    run.plant = plant
    run.fault_units = list(spec.fault_units)
    run.output_units = list(spec.output_units)
    return run


def _number(text: str) -> int | float | str:
    """A DiagnosticStatus value (always a string) as the number it holds."""
    try:
        f = float(text)
    except (TypeError, ValueError):
        return text
    return int(f) if f.is_integer() else f


def _clean(v: Any) -> Any:
    if isinstance(v, (float, np.floating)):
        return None if not math.isfinite(float(v)) else float(v)
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    return v


def evaluate_run(run: RunData, grace_s: float = 5.0, active_eps: float = 1e-12) -> dict:
    """Per-channel metrics of :mod:`fdi_monitor.metrics` (see the module docstring)."""
    from fdi_monitor import metrics

    if not grace_s >= 0:
        raise ValueError(f"`grace_s` = {grace_s!r}: must be ≥ 0")
    t = run.t
    A = np.abs(run.fault_true) > active_eps
    D = run.detected
    fa = metrics.false_alarms(t, D, A, grace=grace_s)
    missed = metrics.missed_detections(t, D, A, grace=grace_s)
    out: dict[str, dict] = {}
    for j, ch in enumerate(run.channels):
        wins = metrics.fault_windows(A[:, j], t)
        delays = [metrics.detection_delay(t, D[:, j], a, b, grace_s) for a, b in wins]
        detected_delays = [d for d in delays if not math.isnan(d)]
        mask = A[:, j] & run.has_output
        iso = metrics.isolation_accuracy(run.isolated, A, mask=mask) if mask.any() else {"exact": float("nan")}
        if mask.any() and np.any(run.fault_true[mask, j] != 0):
            nr = float(metrics.fault_estimate_nrmse(run.fault_true[:, j], np.nan_to_num(run.fault_est[:, j]),
                                                    mask=mask)[0]) if hasattr(metrics, "fault_estimate_nrmse") \
                else float("nan")
        else:
            nr = float("nan")
        out[ch] = {
            "detection_delay_s": float(np.mean(detected_delays)) if detected_delays else float("nan"),
            "false_alarms": int(fa["episodes"][j]),
            "missed_detections": int(missed[j]),
            "isolation_accuracy": float(iso["exact"]),
            "estimate_nrmse": nr,
            "fault_windows": len(wins),
            "detection_delays_s": delays,
        }
    return out


def evaluate_bag(bag: str | Path, plant: str, outputs_bag: str | Path | None = None,
                 grace_s: float = 5.0, observer_params: dict | None = None) -> dict:
    """``{"channels": {name: metrics}, "plant", "bag", "samples", "duration_s", ...}``."""
    run = load_run(bag, plant, outputs_bag, observer_params)
    return summary_of(run, bag, outputs_bag, grace_s)


def summary_of(run: RunData, bag, outputs_bag, grace_s: float = 5.0) -> dict:
    summary = {
        "channels": evaluate_run(run, grace_s),
        "plant": run.plant,
        "bag": str(bag),
        "outputs_bag": str(outputs_bag) if outputs_bag is not None else str(bag),
        "samples": int(run.t.size),
        "samples_with_output": int(run.has_output.sum()),
        "duration_s": float(run.t[-1] - run.t[0]) if run.t.size > 1 else 0.0,
        "grace_s": grace_s,
        "observer_counters": run.diag_counts,
        "observer_counters_at_s": getattr(run, "diag_counts_t", None),
        "units": dict(zip(run.channels, run.fault_units)),
    }
    return _clean(summary)


METRICS_HELP = """\
How to read the table: *detection delay* is the mean time from a fault's onset to the first
ERROR on its channel; *false alarms* count the alarm episodes outside every fault window
(and its grace period); *missed* counts the fault windows without an alarm. *Isolation
accuracy* is, over the samples while this channel's fault is active and some fault is
isolated, the fraction at which the isolated set is exactly the set of active faults: it is
lowered by a flag that stays on after its own fault ended while another one is active, by a
second channel flagged alongside the right one, and by a fault that passes through zero
(a sinusoid: its evaluated residual drops under the threshold, WARN slivers in the flags
timeline). *Estimate NRMSE* is the RMS error of the fault estimate over the fault window,
divided by the RMS of the true fault (0 = perfect)."""

_METRIC_COLS = [("detection_delay_s", "detection delay (s)"), ("false_alarms", "false alarms"),
                ("missed_detections", "missed"), ("isolation_accuracy", "isolation accuracy"),
                ("estimate_nrmse", "estimate NRMSE")]


def summary_table(summary: dict, markdown: bool = True) -> str:
    """The per-channel metrics as a markdown (or plain) table."""
    def fmt(v):
        if v is None:
            return "–"
        if isinstance(v, float):
            return f"{v:.3g}"
        return str(v)
    head = ["channel"] + [c[1] for c in _METRIC_COLS]
    rows = [[ch] + [fmt(m.get(k)) for k, _ in _METRIC_COLS] for ch, m in summary["channels"].items()]
    if markdown:
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        lines += ["| " + " | ".join(r) + " |" for r in rows]
        return "\n".join(lines)
    widths = [max(len(str(x)) for x in col) for col in zip(head, *rows)]
    return "\n".join("  ".join(str(x).ljust(w) for x, w in zip(r, widths)) for r in [head] + rows)


def _save(plt, fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def _finish_channel_figure(plt, fig, axes, title: str, path: Path, ncol: int = 1) -> Path:
    """Legend on the top panel, time label on the bottom one, title; save and close."""
    axes[0, 0].legend(loc="lower left", bbox_to_anchor=(0.0, 1.0), fontsize=7, ncol=max(ncol, 3),
                      frameon=False, borderaxespad=0.2)
    axes[-1, 0].set_xlabel("t [s]")
    fig.suptitle(title)
    return _save(plt, fig, path)


def _shade_faults(ax, t: np.ndarray, active: np.ndarray, label: bool = False) -> None:
    """Light background over the samples where this channel's true fault is active."""
    from fdi_monitor.metrics import fault_windows

    for k, (a, b) in enumerate(fault_windows(active, t)):
        ax.axvspan(a, b, color="0.85", lw=0, zorder=0, label="fault active" if label and k == 0 else None)


def _zoom_window(run: RunData, j: int) -> tuple[float, float]:
    """Time span around channel ``j``'s first fault (its onset and end with a margin of a
    third of its length, at least 0.2 s); no fault on ``j``: the first fault of any channel."""
    from fdi_monitor.metrics import fault_windows

    t = run.t
    if t.size == 0:
        return 0.0, 1.0
    wins = fault_windows(np.abs(run.fault_true[:, j]) > 1e-12, t)
    if not wins:
        wins = fault_windows((np.abs(run.fault_true) > 1e-12).any(axis=1), t)
    if not wins:
        mid = 0.5 * (t[0] + t[-1])
        return mid - 0.5, mid + 0.5
    a, b = wins[0]
    b = a + min(b - a, 2.0)          # a long fault: its onset matters most
    margin = max(0.2, (b - a) / 3.0)
    return max(t[0], a - margin), min(t[-1], b + margin)


def _outputs_figure(plt, run: RunData, step: int, path: Path) -> Path:
    """Per output: the output error y − ŷ over the whole run (fault windows shaded), and a
    zoom around the fault of that channel with measured y, estimate ŷ and the true output."""
    l = min(len(run.channels), run.y.shape[1])
    t = run.t[::step]
    fig, axes = plt.subplots(l, 2, figsize=(11, 2.3 * l), squeeze=False,
                             gridspec_kw={"width_ratios": [3, 2]})
    has_true = bool(np.isfinite(run.y_true).any())
    for j in range(l):
        unit = run.output_units[j]
        ax = axes[j, 0]
        _shade_faults(ax, run.t, np.abs(run.fault_true[:, j]) > 1e-12, label=j == 0)
        ax.plot(t, run.y[::step, j] - run.y_hat[::step, j], lw=0.6, color="C4", label="y − ŷ (measured − estimate)")
        ax.set_ylabel(f"{run.channels[j]} y − ŷ [{unit}]")
        ax.grid(alpha=0.3)
        if j == l - 1:
            ax.set_xlabel("t [s]")
        a, b = _zoom_window(run, j)
        sel = (run.t >= a) & (run.t <= b)
        zs = max(1, int(sel.sum()) // 4000)
        tz = run.t[sel][::zs]
        ax.axvspan(a, b, fill=False, ec="C3", lw=0.8, zorder=3)
        zx = axes[j, 1]
        _shade_faults(zx, run.t[sel], np.abs(run.fault_true[sel, j]) > 1e-12)
        zx.plot(tz, run.y[sel, j][::zs], lw=0.7, color="C0", label="measured y")
        zx.plot(tz, run.y_hat[sel, j][::zs], lw=0.9, color="C1", label="estimate ŷ")
        if has_true:
            zx.plot(tz, run.y_true[sel, j][::zs], lw=0.8, ls="--", color="C2",
                    label="true output (no noise, no sensor fault)")
        zx.set_title(f"zoom {a:.3g}–{b:.3g} s (red box)", fontsize=8)
        zx.set_ylabel(f"{run.channels[j]} [{unit}]")
        zx.grid(alpha=0.3)
        if j == l - 1:
            zx.set_xlabel("t [s]")
    handles, labels = [], []
    for ax in (axes[0, 0], axes[0, 1]):
        h, lb = ax.get_legend_handles_labels()
        handles += h
        labels += lb
    fig.suptitle("Outputs: output error over the run, and a zoom around each fault")
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    fig.legend(handles, labels, loc="upper center", ncol=len(labels), fontsize=7,
               bbox_to_anchor=(0.5, 0.965), frameon=False)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def write_figures(run: RunData, out_dir: Path, decimate: int | None = None) -> list[Path]:
    """PNG figures of a run (matplotlib, Agg backend)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    K = run.t.size
    step = decimate or max(1, K // 5000)
    t = run.t[::step]
    l = len(run.channels)
    units = run.fault_units
    files = []

    files.append(_outputs_figure(plt, run, step, out_dir / "outputs.png"))

    fig, axes = plt.subplots(l, 1, figsize=(9, 2.2 * l), sharex=True, squeeze=False)
    for j in range(l):
        ax = axes[j, 0]
        ax.plot(t, run.fault_true[::step, j], lw=1.0, color="k", label="true fault")
        ax.plot(t, run.fault_est[::step, j], lw=0.7, label="fault estimate")
        ax.set_ylabel(f"{run.channels[j]} [{units[j]}]")
        ax.grid(alpha=0.3)
    files.append(_finish_channel_figure(plt, fig, axes, "Fault estimates vs true faults", out_dir / "faults.png"))

    fig, axes = plt.subplots(l, 1, figsize=(9, 2.2 * l), sharex=True, squeeze=False)
    for j in range(l):
        ax = axes[j, 0]
        _shade_faults(ax, run.t, np.abs(run.fault_true[:, j]) > 1e-12, label=j == 0)
        ev = run.evaluation[::step, j]
        thr = run.threshold[::step, j]
        ax.plot(t, ev, lw=0.7, color="C0", label="evaluated residual", zorder=3)
        # the evaluation is a magnitude (never negative) for the shipped monitors: one
        # threshold line; a signed statistic gets the mirrored one too
        signed = bool(np.nanmin(ev, initial=0.0) < 0) if np.isfinite(ev).any() else False
        # the adaptive threshold rises at every input step: a light band under it (the
        # region that is not an alarm) reads better than a dense line of spikes
        label = ("within ± threshold" if signed else "below threshold") + " (threshold as published in the diagnostics)"
        ax.fill_between(t, -thr if signed else 0.0, thr, step="post", color="r", alpha=0.13, lw=0,
                        label=label)
        ax.plot(t, thr, lw=0.5, color="r", alpha=0.8, drawstyle="steps-post")
        if signed:
            ax.plot(t, -thr, lw=0.5, color="r", alpha=0.8, drawstyle="steps-post")
        else:
            ax.set_ylim(bottom=0.0)
        ax.set_ylabel(f"{run.channels[j]} [{units[j]}]")
        ax.grid(alpha=0.3)
    files.append(_finish_channel_figure(plt, fig, axes, "Residual evaluation vs thresholds", out_dir / "residuals.png"))

    fig, ax = plt.subplots(figsize=(9, 0.8 + 0.7 * l))
    colors = {-1: "#dddddd", 0: "#4caf50", 1: "#ffc107", 2: "#e53935", 3: "#9e9e9e"}
    for j in range(l):
        lv = run.level[:, j]
        active = np.abs(run.fault_true[:, j]) > 1e-12
        change = np.flatnonzero(np.diff(np.concatenate([[-9], lv, [-9]])) != 0)
        for a, b in zip(change[:-1], change[1:]):
            ax.barh(j + 0.15, run.t[min(b, K - 1)] - run.t[a], left=run.t[a], height=0.45,
                    color=colors.get(int(lv[a]), "k"))
        edges = np.flatnonzero(np.diff(np.concatenate([[0], active.astype(int), [0]])) != 0)
        for a, b in zip(edges[::2], edges[1::2]):
            ax.barh(j - 0.25, run.t[min(b, K - 1)] - run.t[a], left=run.t[a], height=0.2, color="k")
    ax.set_yticks(range(l))
    ax.set_yticklabels(run.channels)
    ax.set_xlabel("t [s]")
    ax.set_title("Flags (green OK, amber WARN, red ERROR; black bar: true fault active)")
    files.append(_save(plt, fig, out_dir / "flags.png"))
    return files


def write_report(bag: str | Path, out_dir: str | Path, plant: str,
                 outputs_bag: str | Path | None = None, summary: dict | None = None,
                 grace_s: float = 5.0, extra: str = "", run: "RunData | None" = None,
                 figures: list[Path] | None = None) -> Path:
    """Figures + ``report.md`` (+ ``summary.json`` if not given) in ``out_dir``; ``run``
    and ``figures`` already made by the caller are not made again."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if run is None:
        run = load_run(bag, plant, outputs_bag)
    if summary is None:
        summary = summary_of(run, bag, outputs_bag, grace_s)
        (out_dir / "summary.json").parent.mkdir(parents=True, exist_ok=True)
        (out_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    figs = figures if figures is not None else write_figures(run, out_dir)
    lines = [f"# Fault monitoring report — {plant}", "",
             f"- bag: `{bag}`", f"- observer outputs: `{outputs_bag or bag}`",
             f"- samples: {summary['samples']} ({summary['duration_s']:.1f} s); "
             f"with observer output: {summary['samples_with_output']}",
             f"- grace after a fault ends (detections still counted, no false alarms): {summary['grace_s']} s",
             ""]
    if summary.get("observer_counters"):
        c = summary["observer_counters"]
        at = summary.get("observer_counters_at_s")
        when = "" if at is None else (
            f" as of its last /diagnostics message (t = {at:.3f} s; the samples after it are "
            f"counted in the next message, which the end of the run leaves unpublished)")
        lines.append(f"- observer input counters{when}: " + ", ".join(f"{k} {v}" for k, v in c.items()))
        final = summary.get("replay_counters")
        if final:
            # the diagnostics say "gaps" for the guard's "gap" counter
            name = {"gaps": "gap"}
            lines.append("- counters over every sample (the replay; the observer's log says the "
                         "same at exit): " + ", ".join(f"{k} {final[name.get(k, k)]}" for k in c
                                                       if name.get(k, k) in final))
        lines.append("")
    if summary.get("units"):
        lines += ["- units (topics, residuals, fault estimates, thresholds): "
                  + ", ".join(f"{ch} {u}" for ch, u in summary["units"].items()), ""]
    lines += ["## Metrics per channel", "", summary_table(summary), "", METRICS_HELP, ""]
    if extra:
        lines += [extra, ""]
    titles = {"outputs.png": "Outputs: output error and a zoom around each fault", "faults.png": "Fault estimates vs true faults",
              "residuals.png": "Residual evaluation vs thresholds", "flags.png": "Flags timeline"}
    lines += ["## Figures", ""]
    for f in figs:
        lines += [f"### {titles.get(f.name, f.name)}", "", f"![{f.stem}]({f.name})", ""]
    path = out_dir / "report.md"
    path.write_text("\n".join(lines))
    return path
