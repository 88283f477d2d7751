"""Additive sensor faults injected into recorded fault-free data: what the monitor detects.

For each bag, the faults given (``CHANNEL:KIND:AMPLITUDE[:START:END]``, kinds ``step``,
``ramp`` (AMPLITUDE per second), ``sine`` (AMPLITUDE, 0.2 Hz), ``pulse`` (AMPLITUDE for
1 s out of every 2 s)) are added to the recorded outputs and the monitor is run on the
result.  Reported per fault: detection delay of its own channel, whether it was isolated
(the monitor's isolated fault set contains it during the window), and the NRMSE of the
fault estimate against the injected fault; per bag: false alarms outside the fault windows
(plus a grace of ``grace_s``).  Per channel: the minimal detectable step, the smallest
amplitude that is detected within ``mdf_window_s`` on every bag: a doubling (or, when the
starting amplitude is already detected, halving) search brackets it within a factor of 2, then
a bisection narrows the bracket.

**Limitation.**  In closed loop a real sensor fault also reaches the controller, which then
moves the plant; offline injection adds the fault to the recorded outputs and leaves the
recorded inputs and the plant's trajectory unchanged.  The detection figures here are those of
an open-loop or well-decoupled plant; for a plant whose controller uses the faulty sensor,
confirm them on recordings of real (or hardware-in-the-loop) faults.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from fdi_monitor import metrics
from fdi_monitor.faults import profile_from_spec

from .identify import WorkflowError
from .records import Record, RecordError, parse_signal, read_record

__all__ = ["Injection", "parse_injection", "inject", "validate_records", "validate_from_bags", "LIMITATION",
           "minimal_detectable", "make_plots"]

LIMITATION = ("In closed loop a real sensor fault also reaches the controller, which offline injection does not "
              "reproduce: the injected fault changes the recorded outputs only, never the inputs or the plant's "
              "trajectory.")
KINDS = ("step", "ramp", "sine", "pulse")


@dataclass(frozen=True)
class Injection:
    """One additive sensor fault on ``channel`` (a monitor channel name)."""

    channel: str
    kind: str
    amplitude: float
    start: float
    end: float

    def spec(self) -> dict:
        if self.kind == "step":
            return {"type": "step", "amplitude": self.amplitude, "start": self.start, "end": self.end}
        if self.kind == "ramp":
            return {"type": "ramp", "slope": self.amplitude, "start": self.start, "end": self.end}
        if self.kind == "sine":
            return {"type": "sinusoid", "amplitude": self.amplitude, "frequency_hz": 0.2, "start": self.start,
                    "end": self.end}
        return {"type": "intermittent", "amplitude": self.amplitude, "period": 2.0, "duty": 0.5,
                "start": self.start, "end": self.end}

    def to_dict(self) -> dict:
        return {"channel": self.channel, "kind": self.kind, "amplitude": self.amplitude, "start": self.start,
                "end": self.end}


def parse_injection(text: str, default_start: float = 10.0, default_end: float = 20.0) -> Injection:
    """``CHANNEL:KIND:AMPLITUDE[:START:END]`` (seconds from the bag's first sample)."""
    parts = str(text).split(":")
    if len(parts) not in (3, 5):
        raise ValueError(f"--inject {text!r}: expected CHANNEL:step|ramp|sine|pulse:AMPLITUDE[:START:END]")
    ch, kind = parts[0], parts[1]
    if kind not in KINDS:
        raise ValueError(f"--inject {text!r}: kind {kind!r}, expected one of {KINDS}")
    try:
        amp = float(parts[2])
        start, end = (float(parts[3]), float(parts[4])) if len(parts) == 5 else (default_start, default_end)
    except ValueError:
        raise ValueError(f"--inject {text!r}: AMPLITUDE, START and END must be numbers") from None
    if not end > start:
        raise ValueError(f"--inject {text!r}: END must be after START")
    return Injection(ch, kind, amp, start, end)


def inject(record: Record, channels: Sequence[str], injections: Sequence[Injection]) -> tuple[np.ndarray, np.ndarray]:
    """Outputs with the faults added, and the injected fault matrix (K, p)."""
    F = np.zeros_like(record.y)
    for inj in injections:
        if inj.channel not in channels:
            raise WorkflowError(f"--inject {inj.channel}: no such channel; the monitor's are {list(channels)}")
        F[:, list(channels).index(inj.channel)] += profile_from_spec(inj.spec()).values(record.t)
    return record.y + F, F


def _run(monitor, r: Record, Y: np.ndarray):
    monitor.reset(r.u[0], r.y[0])
    return monitor.run_batch(r.t, r.u, Y)


def _score(r: Record, b, F: np.ndarray, injections: Sequence[Injection], channels: Sequence[str],
           skip_s: float, grace_s: float, settle_s: float) -> dict:
    D = np.asarray(b.detected, dtype=bool)
    t = r.t
    valid = t >= skip_s
    active = np.zeros_like(D)
    for inj in injections:
        j = list(channels).index(inj.channel)
        active[:, j] |= (t >= inj.start) & (t < inj.end)
    any_active = active.any(axis=1)
    # false alarms: rising edges of any channel's detection outside every window (+ grace)
    fa = metrics.false_alarms(t[valid], D[valid].any(axis=1, keepdims=True), any_active[valid, None], grace_s)
    faults = []
    for inj in injections:
        j = list(channels).index(inj.channel)
        delay = metrics.detection_delay(t, D[:, j], inj.start, inj.end)
        win = (t >= inj.start) & (t < inj.end)
        I = np.asarray(b.isolated, dtype=bool)          # (K, faults): isolated fault set per sample
        iso = I[:, j]
        wrong = np.delete(I, j, axis=1).any(axis=1)
        est_m = win & (t >= inj.start + settle_s)
        est = np.asarray(b.fault_estimate)[:, j]
        with np.errstate(all="ignore"):
            nr = float(metrics.fault_estimate_nrmse(F[est_m, j], est[est_m])[0]) if est_m.any() else float("nan")
        faults.append({**inj.to_dict(), "detected": bool(np.isfinite(delay)),
                       "delay_s": None if not np.isfinite(delay) else delay,
                       "isolated": bool(iso[win].any()), "isolated_fraction": float(iso[win].mean()),
                       "wrongly_isolated_fraction": float(wrong[win].mean()),
                       "estimate_nrmse": None if not np.isfinite(nr) else nr})
    return {"bag": r.bag, "duration_s": r.duration, "false_alarms": int(fa["episodes"][0]),
            "false_alarm_hours": float((~any_active[valid]).sum() * r.sample_time / 3600), "faults": faults}


def minimal_detectable(monitor, records: Sequence[Record], channels: Sequence[str], *, start: float = 10.0,
                       window_s: float = 5.0, iterations: int = 7, initial: Sequence[float] | None = None,
                       span_s: float = 20.0) -> dict:
    """Per channel, the smallest step amplitude detected within ``window_s`` on every record
    (a segment of ``span_s`` seconds around ``start`` is replayed per trial)."""
    out = {}
    for j, ch in enumerate(channels):
        def detected_everywhere(a: float) -> bool:
            for r in records:
                lo = max(0, int(round((start - span_s / 2) / r.sample_time)))
                hi = min(len(r), int(round((start + span_s / 2) / r.sample_time)))
                seg = r.slice(lo, hi)
                st = start - lo * r.sample_time
                inj = Injection(ch, "step", a, st, st + window_s)
                Y, _ = inject(seg, channels, [inj])
                b = _run(monitor, seg, Y)
                if not np.isfinite(metrics.detection_delay(seg.t, np.asarray(b.detected)[:, j], st, st + window_s)):
                    return False
            return True
        a = float(initial[j]) if initial is not None else float(np.std(np.vstack([r.y[:, j] for r in records]))) or 1.0
        # bracket [lo, hi] = [hi/2, hi] first (doubling up, or halving down when the first
        # amplitude is already detected), so that the bisection's resolution is relative to
        # the answer, not to the starting amplitude (a signal's spread can be 100x its MDF)
        hi, lo = a, None
        if detected_everywhere(hi):
            for _ in range(30):
                if not detected_everywhere(hi / 2):
                    lo = hi / 2
                    break
                hi /= 2
            else:
                lo = 0.0
        else:
            for _ in range(20):
                hi *= 2
                if detected_everywhere(hi):
                    lo = hi / 2
                    break
            else:
                out[ch] = None
                continue
        for _ in range(iterations):
            mid = 0.5 * (lo + hi)
            if detected_everywhere(mid):
                hi = mid
            else:
                lo = mid
        out[ch] = {"amplitude": hi, "bracket": [lo, hi], "window_s": window_s}
    return out


def validate_records(monitor, records: Sequence[Record], channels: Sequence[str], injections: Sequence[Injection],
                     *, skip_s: float = 1.0, grace_s: float = 2.0, settle_s: float = 1.0, mdf: bool = True,
                     progress: Callable[[str], None] | None = None) -> tuple[dict, list]:
    say = progress or (lambda s: None)
    runs, per_bag = [], []
    for r in records:
        say(f"validating {r.bag}")
        Y, F = inject(r, channels, injections)
        b = _run(monitor, r, Y)
        runs.append((r, Y, F, b))
        per_bag.append(_score(r, b, F, injections, channels, skip_s, grace_s, settle_s))
    fa = sum(p["false_alarms"] for p in per_bag)
    hours = sum(p["false_alarm_hours"] for p in per_bag)
    summary = {"false_alarms": fa, "false_alarm_hours": hours,
               "false_alarms_per_hour": fa / hours if hours > 0 else None,
               "detected": [sum(p["faults"][i]["detected"] for p in per_bag) for i in range(len(injections))],
               "isolated": [sum(p["faults"][i]["isolated"] for p in per_bag) for i in range(len(injections))],
               "runs": len(per_bag)}
    for i, inj in enumerate(injections):
        d = [p["faults"][i]["delay_s"] for p in per_bag if p["faults"][i]["delay_s"] is not None]
        summary.setdefault("delay_s", []).append({"channel": inj.channel, "mean": float(np.mean(d)) if d else None,
                                                  "max": float(np.max(d)) if d else None})
    report = {"injections": [i.to_dict() for i in injections], "summary": summary, "per_bag": per_bag,
              "limitation": LIMITATION}
    if mdf:
        say("minimal detectable faults")
        report["minimal_detectable_step"] = minimal_detectable(monitor, records, channels)
    return report, runs


def validate_from_bags(monitor_path: str | Path, bags: Sequence[str | Path], injections: Sequence[Injection], *,
                       mdf: bool = True, progress: Callable[[str], None] | None = None) -> tuple[dict, list, list]:
    """Load the monitor, read the bags with its recorded signal mapping, validate."""
    from fdi_monitor.monitor import load_monitor

    from fdi_monitor.yamlsafe import safe_load_yaml

    doc = safe_load_yaml(monitor_path, "monitor file")
    io = ((doc or {}).get("provenance") or {}).get("io")
    if not io:
        raise WorkflowError(f"{monitor_path}: no signal mapping (provenance `io`); calibrate it with "
                            "`fdi-monitor calibrate`")
    inputs = [parse_signal(d) for d in io["inputs"]]
    outputs = [parse_signal(d) for d in io["outputs"]]
    monitor = load_monitor(monitor_path)
    channels = list(monitor.channels)
    try:
        records = [read_record(b, inputs, outputs) for b in bags]
    except RecordError as exc:
        raise WorkflowError(str(exc)) from None
    for inj in injections:
        if inj.channel not in channels:
            raise WorkflowError(f"--inject {inj.channel}: no such channel; the monitor's are {channels}")
        for r in records:
            if inj.start >= r.t[-1]:
                raise WorkflowError(f"--inject {inj.channel}: starts at {inj.start} s, bag {r.bag} lasts {r.t[-1]:.1f} s")
    report, runs = validate_records(monitor, records, channels, injections, mdf=mdf, progress=progress)
    report["monitor"] = str(monitor_path)
    return report, runs, channels


def make_plots(runs: Sequence, channels: Sequence[str], directory: str | Path, limit: int = 3) -> list[Path]:
    """Per bag (first ``limit``): output with fault, fault estimate vs injected fault,
    statistic vs threshold, isolated faults."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    for i, (r, Y, F, b) in enumerate(runs[:limit]):
        p = len(channels)
        fig, axes = plt.subplots(3 * p, 1, figsize=(10, 2.0 * 3 * p), sharex=True)
        for j, ch in enumerate(channels):
            axes[3 * j].plot(r.t, Y[:, j], lw=0.5)
            axes[3 * j].set_ylabel(f"{ch} (faulty)", fontsize=7)
            axes[3 * j + 1].plot(r.t, F[:, j], lw=0.9, color="k", label="injected")
            axes[3 * j + 1].plot(r.t, np.asarray(b.fault_estimate)[:, j], lw=0.6, label="estimate")
            axes[3 * j + 1].set_ylabel(f"f {ch}", fontsize=7)
            axes[3 * j + 1].legend(fontsize=6, loc="upper right")
            axes[3 * j + 2].plot(r.t, np.asarray(b.evaluation)[:, j], lw=0.6, label="statistic")
            axes[3 * j + 2].plot(r.t, np.asarray(b.threshold)[:, j], lw=0.8, color="r", label="threshold")
            axes[3 * j + 2].fill_between(r.t, 0, np.asarray(b.evaluation)[:, j].max(),
                                         where=np.asarray(b.detected)[:, j], color="r", alpha=0.15)
            axes[3 * j + 2].set_ylabel(f"|s| {ch}", fontsize=7)
        axes[-1].set_xlabel("t [s]")
        fig.suptitle(f"{Path(r.bag).name}: injected faults, estimates, detections", fontsize=9)
        fig.tight_layout()
        path = directory / f"validation_{i}_{Path(r.bag).name}.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        paths.append(path)
    return paths

