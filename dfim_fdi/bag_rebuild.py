"""The DFIM monitor rebuilt from recorded bags, scored against the shipped simulation-built
monitor: ``python -m dfim_fdi.bag_rebuild --out DIR [--minutes M] [--quick]``.

1. **Record** fault-free bags *through the nodes*: the DFIM simulator node
   (``dfim_simulator``, :mod:`fdi_monitor.nodes.simulator`) and the recorder node
   (:mod:`fdi_monitor.nodes.recorder`) as two OS processes talking over DDS on loopback
   (``ROS_DOMAIN_ID`` from the environment), one pair per bag.  Excitation: the simulator's
   ``scenario`` parameter — ``identification`` / ``validation`` / ``monitoring`` are the
   excitation class of the shipped monitor's own identification and calibration runs
   (:mod:`dfim_fdi.monitor_design`: APRBS speed reference U[0, 200] rpm held U[0.1, 0.5] s,
   PRBS9 load 0/2 N·m, sensor noise 0.5 rpm / 0.05 A / 0.1 A), with ``faults: {}``.
   Seeds (:data:`SEEDS`) are disjoint from every seed the shipped monitor was designed,
   accepted or tuned on; the held-out bags are never used to choose anything.
2. **Build** the monitor with the public commands only: ``fdi-monitor identify bag``
   (the shipped model's identification settings), ``design pi`` (H2, closed form),
   ``calibrate --far --threshold activity`` on the calibration bags (thresholds that rise with
   input activity, with the shipped monitor's 0.05 s low pass); the same calibration with
   ``--threshold fixed`` (0.1 s) is scored too.
3. **The shipped monitor in topic units.**  ``config/dfim_monitor.yaml`` works in rpm while
   the bags carry SI (rad/s, REP 103) and ``fdi-monitor validate`` reads fields as they are;
   :func:`shipped_monitor_in_topic_units` rewrites the same monitor for rad/s (an exact change
   of output units, checked sample for sample by :func:`check_equivalence`) and adds the
   bags' signal mapping (``provenance.io``).
4. **Score both identically** with ``fdi-monitor validate`` on the same held-out bags: a
   fault-free pass (false alarms), then sensor steps on speed, i_rd, i_rq at 1×, 2× and 5× the
   shipped monitor's minimal detectable sizes (0.48 rpm, 0.22 A, 0.11 A), one channel at a time
   in separate windows of each bag, and the minimal detectable step per channel.
5. Two diagnostic monitors scored the same way show where a gap comes from: the bag-built
   observer with the shipped evaluation recipe (:func:`with_shipped_evaluation`), and the
   shipped model through the workflow's ``design`` and ``calibrate`` (same threshold kind as
   the bag-built monitor).
6. Print one table: per channel the delays and minimal detectable steps of every monitor and
   the ratios to the shipped one (target ≤ 1.5), and the false alarms (docs/dfim_from_bags.md).

Bags already complete in ``DIR/bags`` are reused (delete them to record again).
"""
from __future__ import annotations

import argparse
import copy
import json
import math
import os
import shlex
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np
import yaml

__all__ = ["SEEDS", "CHANNELS", "SHIPPED_MDF_SI", "MULTIPLES", "INPUTS", "OUTPUTS", "Plan", "plan_for",
           "record_bag", "record_bags", "shipped_monitor_in_topic_units", "check_equivalence",
           "injection_arguments", "comparison_table", "main"]

CHANNELS = ("speed", "i_rd", "i_rq")
RPM_PER_RAD_S = 60.0 / (2.0 * math.pi)
MEASUREMENT_TOPIC, INPUT_TOPIC = "/dfim/measurement", "/dfim/input"
INPUTS = (f"{INPUT_TOPIC}.vector.x",)
OUTPUTS = tuple(f"{MEASUREMENT_TOPIC}.vector.{c}" for c in "xyz")
TOPIC_UNITS = ("rad/s", "A", "A")
# the shipped monitor's minimal detectable faults (README, docs/seed000.md: 0.48 rpm, 0.22 A,
# 0.11 A), in topic units: the injected step sizes are multiples of these
SHIPPED_MDF_SI = (0.48 / RPM_PER_RAD_S, 0.22, 0.11)
MULTIPLES = (1.0, 2.0, 5.0)
# seeds of the recorded bags: none is a seed the shipped monitor used (identification 0, 1;
# calibration 100-105; acceptance 200-204; faults 300-302; estimate 400-402; latch 610, 611;
# speed channel 630-639; validity 700-702; robustness scoring 710, 711)
SEEDS = {"identification": (800,), "validation": (801,), "calibration": tuple(range(810, 830)),
         "heldout": tuple(range(900, 920))}
# the shipped model's identification settings (config/dfim_multimodel.yaml header)
IDENTIFY_OPTIONS = ("--radius", "0.15", "--order-method", "rdi", "--m-max", "4", "--coupling", "aic")


@dataclass(frozen=True)
class Plan:
    """Bag lengths (s) and counts, fault windows and options of one rebuild."""

    identification_s: float
    validation_s: float
    bag_s: float
    n_calibration: int
    n_heldout: int
    windows: tuple[tuple[float, float], ...]   # one (start, end) per channel, s from the bag's start
    block_s: float = 10.0
    target_clusters: int | None = None
    mdf: bool = True
    quick: bool = False


def plan_for(minutes: float, quick: bool = False) -> Plan:
    """The bags of one rebuild.

    Parameters
    ----------
    minutes : float
        Held-out fault-free minutes, and as many for calibration, in 90 s bags (at least 2 of
        each); identification 120 s, its validation 60 s.
    quick : bool
        Short bags for a test instead: 24 s identification (its last 30 % validates), one
        calibration and one held-out bag of 20 s, two clusters, 1 s blocks for the tail fit,
        no minimal-detectable search.

    Returns
    -------
    Plan

    Raises
    ------
    ValueError
        ``minutes`` is not positive or needs more seeds than :data:`SEEDS` holds.
    """
    if quick:
        return Plan(24.0, 0.0, 20.0, 1, 1, ((3.0, 6.0), (9.0, 12.0), (15.0, 18.0)), block_s=1.0,
                    target_clusters=2, mdf=False, quick=True)
    if not minutes > 0:
        raise ValueError(f"--minutes = {minutes}: must be > 0")
    n = max(2, math.ceil(minutes * 60.0 / 90.0))
    if n > len(SEEDS["heldout"]):
        raise ValueError(f"--minutes = {minutes}: at most {len(SEEDS['heldout']) * 1.5:g} minutes")
    return Plan(120.0, 60.0, 90.0, n, n, ((10.0, 20.0), (35.0, 45.0), (60.0, 70.0)))


# ------------------------------------------------------------------------------------------
# recording through the nodes
# ------------------------------------------------------------------------------------------
def _bag_complete(path: Path, samples: int) -> bool:
    """A closed bag (``metadata.yaml`` written) with ``samples`` messages on both topics."""
    from fdi_monitor.bag import BagReader

    if not (path / "metadata.yaml").exists():
        return False
    try:
        topics = BagReader(path).topics
    except Exception:  # noqa: BLE001 - an unreadable leftover is recorded again
        return False
    return all(t in topics and topics[t].message_count == samples for t in (MEASUREMENT_TOPIC, INPUT_TOPIC))


def _cpu_seconds(pid: int) -> float | None:
    """User + system CPU time of process ``pid`` (Linux ``/proc``; None elsewhere)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _wait_until_idle(pid: int, deadline: float, quiet_cpu_s: float = 0.05, period_s: float = 1.0) -> None:
    """Wait until process ``pid`` used less than ``quiet_cpu_s`` of CPU in ``period_s`` (or the
    deadline); without ``/proc`` wait a fixed 5 s."""
    last = _cpu_seconds(pid)
    if last is None:
        time.sleep(5.0)
        return
    while time.monotonic() < deadline:
        time.sleep(period_s)
        now = _cpu_seconds(pid)
        if now is None or now - last < quiet_cpu_s:
            return
        last = now


def record_bag(path: str | Path, seed: int, duration: float, scenario: str = "monitoring",
               log_dir: str | Path | None = None, timeout_s: float | None = None) -> Path:
    """Record one fault-free bag through the nodes: the ``dfim_simulator`` node publishing
    ``duration`` simulated seconds (``faults: {}``, ``scenario``, ``seed``) to the ``recorder``
    node, two OS processes over DDS on loopback (``ROS_DOMAIN_ID`` of this environment).

    Parameters
    ----------
    path : path
        Bag directory to write (replaced if it exists).
    seed, duration, scenario
        The simulator node's ``seed``, ``duration_s`` (s) and ``scenario`` parameters.
    log_dir : path, optional
        Where the two nodes' logs go (default: ``path.parent / "logs"``).
    timeout_s : float, optional
        Longest wall time for the simulator (default 300 s + 20 × ``duration``).

    Returns
    -------
    Path
        ``path``.

    The simulator waits for the recorder's subscriptions, publishes as fast as it can
    (reliable keep-all: a slow recorder slows it down, no sample is lost) and waits for
    every acknowledgement; then the recorder is stopped with SIGINT and closes the bag.

    Raises
    ------
    RuntimeError
        A node failed, timed out, or the bag lacks samples (the node logs are named).
    """
    from fdi_monitor.commands.launch import NodeProcess, loopback_env, node_command

    path = Path(path)
    if path.exists():
        import shutil

        shutil.rmtree(path)
    log_dir = Path(log_dir) if log_dir is not None else path.parent / "logs"
    samples = int(round(duration * 1000.0))
    env = loopback_env(None)
    rec = NodeProcess("recorder", node_command("recorder", None, {
        "output": str(path), "topics": [MEASUREMENT_TOPIC, INPUT_TOPIC]}, f"recorder_{path.name}"),
        log_dir / f"{path.name}.recorder.log")
    sim = NodeProcess("simulator", node_command("dfim_simulator", None, {
        "seed": int(seed), "scenario": scenario, "faults": "{}", "duration_s": float(duration),
        # as fast as the middleware takes it: stamps are simulation time either way
        "realtime_factor": 1000.0, "wait_for_subscribers": 1, "wait_for_truth_subscribers": 0,
        "wait_timeout_s": 180.0, "start_delay_s": 1.0, "clock_period_s": 0.0, "linger_s": 0.5}),
        log_dir / f"{path.name}.simulator.log")
    rec.start(env)
    sim.start(env)
    deadline = time.monotonic() + (timeout_s if timeout_s is not None else 300.0 + 20.0 * duration)
    try:
        while sim.alive():
            if not rec.alive():
                raise RuntimeError(f"recorder exited early ({rec.last_line() or 'no output'}); log {rec.log_path}")
            if time.monotonic() > deadline:
                raise RuntimeError(f"simulator still running after the timeout; log {sim.log_path}")
            time.sleep(0.2)
        if sim.proc.returncode != 0:
            raise RuntimeError(f"simulator exited with {sim.proc.returncode}: {sim.last_line()}; log {sim.log_path}")
        # the simulator's acknowledgements say the recorder's middleware holds every sample,
        # not that the recorder has written them: on a loaded machine it can be tens of
        # seconds behind, and its shutdown drain is short; stop it once it has gone idle
        _wait_until_idle(rec.proc.pid, deadline)
    finally:
        sim.stop()
        code = rec.stop(timeout=60.0)
    if code != 0:
        raise RuntimeError(f"recorder exited with {code}: {rec.last_line()}; log {rec.log_path}")
    if not _bag_complete(path, samples):
        raise RuntimeError(f"bag {path}: expected {samples} messages on {MEASUREMENT_TOPIC} and {INPUT_TOPIC}; "
                           f"logs in {log_dir}")
    return path


def record_bags(bag_dir: str | Path, plan: Plan, say: Callable[[str], None] = print) -> dict[str, list[str]]:
    """Every bag of ``plan`` under ``bag_dir`` (complete ones are reused)."""
    bag_dir = Path(bag_dir)
    bag_dir.mkdir(parents=True, exist_ok=True)
    jobs = [("identification", "identification", s, plan.identification_s) for s in SEEDS["identification"]]
    if plan.validation_s > 0:
        jobs += [("validation", "validation", s, plan.validation_s) for s in SEEDS["validation"]]
    jobs += [("calibration", "monitoring", s, plan.bag_s) for s in SEEDS["calibration"][:plan.n_calibration]]
    jobs += [("heldout", "monitoring", s, plan.bag_s) for s in SEEDS["heldout"][:plan.n_heldout]]
    out: dict[str, list[str]] = {"identification": [], "validation": [], "calibration": [], "heldout": []}
    for i, (role, scenario, seed, duration) in enumerate(jobs, 1):
        path = bag_dir / f"{role}_{seed}"
        if _bag_complete(path, int(round(duration * 1000))):
            say(f"[record {i}/{len(jobs)}] {path.name}: complete, reused")
        else:
            t = time.monotonic()
            say(f"[record {i}/{len(jobs)}] {path.name}: dfim_simulator (seed {seed}, scenario {scenario}, "
                f"{duration:g} s) -> recorder ...")
            try:
                record_bag(path, seed, duration, scenario)
            except RuntimeError as exc:   # once more: a shared machine can stall a node
                say(f"[record {i}/{len(jobs)}] {path.name}: {exc}; recording it again")
                record_bag(path, seed, duration, scenario)
            say(f"[record {i}/{len(jobs)}] {path.name}: {int(round(duration * 1000))} samples in "
                f"{time.monotonic() - t:.0f} s")
        out[role].append(str(path))
    return out


# ------------------------------------------------------------------------------------------
# the shipped monitor in the bags' units
# ------------------------------------------------------------------------------------------
def _output_scale(units: Sequence[str], target: Sequence[str]) -> np.ndarray:
    from fdi_monitor.pipeline.mapping import unit_factor

    return np.array([unit_factor(u, t) for u, t in zip(units, target)], dtype=float)


def _scaled_model(doc: Mapping, s: np.ndarray, target_units: Sequence[str]) -> dict:
    """A multi-model mapping with output ``j`` multiplied by ``s[j]`` (``y' = S y``).

    Every local model must have ``C = I`` (its states are the outputs, as every first-order
    output-coupled model): then ``x' = S x``, ``A' = S A S⁻¹``, ``B' = S B``, ``D' = S D``,
    ``E' = S E S⁻¹``, ``M' = S M S⁻¹`` and the fault is ``f' = S f``; the validity and envelope
    bounds of the output signals scale by ``s`` (their normalised centres do not change)."""
    d = copy.deepcopy(dict(doc))
    S, Si = np.diag(s), np.diag(1.0 / s)
    for i, m in enumerate(d["models"]):
        C = np.asarray(m["C"], dtype=float)
        if C.shape != S.shape or not np.array_equal(C, np.eye(len(s))):
            raise ValueError(f"models[{i}].C: expected the identity (states = outputs) to change output units")
        m["A"] = (S @ np.asarray(m["A"], float) @ Si).tolist()
        m["B"] = (S @ np.asarray(m["B"], float)).tolist()
        m["D"] = (S @ np.asarray(m["D"], float)).tolist()
        E = np.asarray(m.get("E") or np.zeros((len(s), len(s))), float)
        m["E"] = (S @ E @ Si).tolist()
    d["M"] = (S @ np.asarray(d["M"], float) @ Si).tolist()
    d["output_units"] = list(target_units)

    def scale_bounds(section: dict, keys: Sequence[str]) -> None:
        for key in keys:
            if section.get(key) is None:
                continue
            v = np.asarray(section[key], float)
            for k, sig in enumerate(section["signals"]):
                if str(sig).startswith("y"):
                    v[k] *= s[int(str(sig)[1:])]
            section[key] = v.tolist()
    if d.get("validity"):
        scale_bounds(d["validity"], ("z_min", "z_max"))
    if d.get("envelope"):
        scale_bounds(d["envelope"], ("low", "high", "max_step"))
    return d


_UNITLESS_EVALUATION = {"source", "signal", "tau", "hysteresis", "latch", "release_after_s", "persistence",
                        "warn_ratio"}


def shipped_monitor_in_topic_units(out_dir: str | Path, shipped: str | Path | None = None) -> Path:
    """Write ``out_dir/shipped_monitor_si.yaml`` (and its model ``shipped_multimodel_si.yaml``):
    the shipped DFIM monitor with its speed in rad/s instead of rpm, and the bags' signal
    mapping (``provenance.io``) that ``fdi-monitor validate`` reads.

    The change of units is exact: model (:func:`_scaled_model`), gains ``K_P' = S K_P S⁻¹``,
    ``K_I' = S K_I S⁻¹``, thresholds and adaptive-threshold gains ``× s_j``; filters, latch,
    isolation and validity settings are unit-free.  :func:`check_equivalence` verifies it.

    Raises
    ------
    ValueError
        The monitor has a part whose units this change does not know (another observer kind,
        a gains file, an evaluation key with units).
    """
    from fdi_monitor.plaindata import write_yaml
    from fdi_monitor.resources import config_path

    shipped = Path(shipped) if shipped is not None else config_path("dfim_monitor.yaml")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    doc = yaml.safe_load(shipped.read_text())
    obs = doc["observer"]
    if obs.get("kind") != "pi_multiobserver" or not isinstance(obs.get("model"), str) \
            or not isinstance(obs.get("gains"), Mapping):
        raise ValueError(f"{shipped}: expected a pi_multiobserver with a model file and inline gains")
    model_path = (shipped.parent / obs["model"])
    model = yaml.safe_load(model_path.read_text())
    s = _output_scale(model["output_units"], TOPIC_UNITS)
    io = {"inputs": [{"topic": INPUT_TOPIC, "field": "vector.x", "name": "f_r", "unit": "Hz"}],
          "outputs": [{"topic": MEASUREMENT_TOPIC, "field": f"vector.{a}", "name": c, "unit": u}
                      for a, c, u in zip("xyz", CHANNELS, TOPIC_UNITS)]}
    si_model = _scaled_model(model, s, TOPIC_UNITS)
    # the bags' mapping, as `identify bag` records it: `calibrate` can then read bags for this model
    si_model["provenance"] = dict(si_model.get("provenance") or {}, io=io)
    write_yaml(out_dir / "shipped_multimodel_si.yaml", si_model,
               f"{model_path.name} with outputs in {', '.join(TOPIC_UNITS)} and the bags' signal mapping "
               "(dfim_fdi.bag_rebuild)")
    S, Si = np.diag(s), np.diag(1.0 / s)
    g = dict(obs["gains"])
    if g.get("K_P") is not None:
        g["K_P"] = [(S @ np.asarray(k, float) @ Si).tolist() for k in g["K_P"]]
    g["K_I"] = (S @ np.asarray(g["K_I"], float) @ Si).tolist()
    doc["observer"] = dict(obs, model="shipped_multimodel_si.yaml", gains=g)
    ev = dict(doc["evaluation"])
    unknown = set(ev) - _UNITLESS_EVALUATION - {"thresholds", "adaptive"}
    if unknown:
        raise ValueError(f"{shipped}: evaluation keys {sorted(unknown)}: their units are not known here")
    ev["thresholds"] = (np.asarray(ev["thresholds"], float) * s).tolist()
    if "adaptive" in ev:
        ev["adaptive"] = dict(ev["adaptive"], gain=(np.asarray(ev["adaptive"]["gain"], float) * s).tolist())
    doc["evaluation"] = ev
    if isinstance(doc.get("validity"), Mapping) and doc["validity"].get("plausibility"):
        raise ValueError(f"{shipped}: explicit plausibility limits: their units are not converted here")
    doc["provenance"] = dict(doc.get("provenance") or {}, io=io,
                             units_changed_from=str(shipped), output_scale=s.tolist())
    path = out_dir / "shipped_monitor_si.yaml"
    write_yaml(path, doc, f"{shipped.name} in topic units (speed rad/s) with the bags' signal mapping; "
                          "written by dfim_fdi.bag_rebuild")
    return path


def check_equivalence(si_monitor: str | Path, bag: str | Path, shipped: str | Path | None = None,
                      seconds: float = 20.0) -> dict:
    """Run the shipped monitor on a bag's data in its own units (rpm) and the topic-unit monitor
    on the same data in rad/s.

    Parameters
    ----------
    si_monitor : path
        Written by :func:`shipped_monitor_in_topic_units`.
    bag : path
        A bag with the mapped topics.
    shipped : path, optional
        The original monitor (default ``config/dfim_monitor.yaml``).
    seconds : float
        Length of the stretch compared, from the bag's start.

    Returns
    -------
    dict
        ``samples``, ``max_relative_difference`` (of the statistic ``s·e_rpm`` against
        ``e_rad/s``, relative to its largest value) and ``detections_identical`` (detections
        and isolations equal on every sample).
    """
    from fdi_monitor.monitor import load_monitor
    from fdi_monitor.resources import config_path
    from fdi_monitor.workflow.records import parse_signal, read_record

    shipped = Path(shipped) if shipped is not None else config_path("dfim_monitor.yaml")
    io = yaml.safe_load(Path(si_monitor).read_text())["provenance"]
    s = np.asarray(io["output_scale"], float)
    rec = read_record(bag, [parse_signal(d) for d in io["io"]["inputs"]],
                      [parse_signal(d) for d in io["io"]["outputs"]])
    n = min(len(rec), int(round(seconds / rec.sample_time)))
    t, u, y = rec.t[:n], rec.u[:n], rec.y[:n]
    results = []
    for path, yy in ((shipped, y / s), (si_monitor, y)):
        m = load_monitor(path)
        m.reset(u[0], yy[0])
        results.append(m.run_batch(t, u, yy))
    a, b = results
    ea, eb = np.asarray(a.evaluation) * s, np.asarray(b.evaluation)
    rel = float(np.max(np.abs(ea - eb)) / max(float(np.max(np.abs(ea))), 1e-300))
    same = bool(np.array_equal(np.asarray(a.detected), np.asarray(b.detected))
                and np.array_equal(np.asarray(a.isolated), np.asarray(b.isolated)))
    return {"samples": int(n), "max_relative_difference": rel, "detections_identical": same}


def with_shipped_evaluation(monitor_path: str | Path, calibration_bags: Sequence[str | Path],
                            out_path: str | Path, skip_s: float = 1.0) -> Path:
    """A diagnostic, not a workflow step: the observer of ``monitor_path`` (a monitor written by
    ``fdi-monitor calibrate``) with the *shipped* monitor's evaluation recipe instead of fixed
    thresholds — its variant of :data:`dfim_fdi.monitor_design.VARIANTS` (low pass and
    activity-adaptive threshold ``h_j(k) = base_j + gain_j·a(k)``, safety factor per channel by
    leave-one-bag-out), calibrated by :func:`dfim_fdi.monitor_design.calibrate_variant` on the
    same calibration bags, with the shipped decision latch.  Shows how much of the gap to the
    shipped monitor the workflow's fixed thresholds account for."""
    from fdi_monitor import observers
    from fdi_monitor.plaindata import to_plain, write_yaml
    from fdi_monitor.resources import config_path
    from fdi_monitor.workflow.records import parse_signal, read_record

    from . import monitor_design as md

    monitor_path, out_path = Path(monitor_path), Path(out_path)
    doc = yaml.safe_load(monitor_path.read_text())
    io = doc["provenance"]["io"]
    inputs, outputs = [parse_signal(d) for d in io["inputs"]], [parse_signal(d) for d in io["outputs"]]
    records = [read_record(b, inputs, outputs) for b in calibration_bags]
    observer = observers.create(doc["observer"], monitor_path.parent)
    signals = [md.observe(observer, {"u": r.u, "y": r.y})["fault_signal"] for r in records]
    variant_name = yaml.safe_load(config_path("dfim_monitor.yaml").read_text())["provenance"]["variant"]
    info: dict = {}
    ev = md.calibrate_variant(md.VARIANTS[variant_name], signals, [r.u for r in records],
                              records[0].sample_time, skip=skip_s, info=info)
    doc["evaluation"] = to_plain({"source": "fault_signal", **md.DECISION, **ev})
    doc["provenance"] = dict(doc["provenance"], evaluation={
        "made_by": "dfim_fdi.bag_rebuild.with_shipped_evaluation", "variant": variant_name,
        "calibration_bags": [str(b) for b in calibration_bags], "info": to_plain(info)})
    if out_path.resolve().parent != monitor_path.resolve().parent:
        raise ValueError(f"`out_path` {out_path}: must be next to {monitor_path} (relative model and gains)")
    write_yaml(out_path, doc, f"{monitor_path.name} with the shipped monitor's evaluation ({variant_name}); "
                              "a diagnostic of dfim_fdi.bag_rebuild")
    return out_path


# ------------------------------------------------------------------------------------------
# scoring and the table
# ------------------------------------------------------------------------------------------
def injection_arguments(multiple: float, windows: Sequence[tuple[float, float]]) -> list[str]:
    """``--inject`` values: a step of ``multiple`` × the shipped minimal detectable size on each
    channel, in its own window."""
    return [f"{c}:step:{multiple * a:.6g}:{w0:g}:{w1:g}"
            for c, a, (w0, w1) in zip(CHANNELS, SHIPPED_MDF_SI, windows)]


def _ratio(a, b):
    if a is None or b is None or not b > 0:
        return None
    return a / b


COLUMNS = (("bag", "**bag-built** (workflow, activity thresholds)"),
           ("bag_fixed", "bag-built, fixed thresholds (workflow)"),
           ("bag_adaptive", "bag-built observer, shipped evaluation (diagnostic)"),
           ("shipped_model", "shipped model, workflow gains and evaluation (diagnostic)"),
           ("shipped", "**shipped** monitor"))


def comparison_table(results: Mapping) -> tuple[str, dict]:
    """The markdown table of a rebuild's ``results`` (see :func:`main`) and the ratios
    bag-built / shipped per channel and quantity (None: one of the two did not detect)."""
    rows, ratios, fixed_ratios, diag_ratios = [], {}, {}, {}
    mdf = results["mdf"]
    columns = [(w, label) for w, label in COLUMNS if w in results]
    who = [w for w, _ in columns]
    ib, i_ship = who.index("bag"), who.index("shipped")
    i_fix = who.index("bag_fixed") if "bag_fixed" in who else None
    i_diag = who.index("bag_adaptive")

    def fmt(v, digits=3):
        return "—" if v is None else f"{v:.{digits}g}"
    ratio_heads = ["ratio bag-built / shipped"] + (["ratio fixed / shipped"] if i_fix is not None else []) + \
        ["ratio diagnostic (bag-built observer) / shipped"]
    head = ("| channel | quantity | " + " | ".join(label for _, label in columns) + " | " + " | ".join(ratio_heads)
            + " |\n|---|---|" + "---|" * (len(columns) + len(ratio_heads)))

    def ratio_cells(values, key, ch):
        out = []
        for i, store in ((ib, ratios), (i_fix, fixed_ratios), (i_diag, diag_ratios)):
            if i is None:
                continue
            r = _ratio(values[i], values[i_ship])
            store.setdefault(ch, {})[key] = r
            out.append(fmt(r))
        return " | ".join(out)
    for j, ch in enumerate(CHANNELS):
        unit = TOPIC_UNITS[j]
        for mult in results["multiples"]:
            key = f"{mult:g}x"
            d = [results[w]["delays"][key][j] for w in who]
            rc = ratio_cells([x["mean"] for x in d], f"delay_{key}", ch)
            size = mult * SHIPPED_MDF_SI[j]
            cells = " | ".join(f"{fmt(x['mean'])} ({fmt(x['max'])}); {x['detected']}/{x['runs']}" for x in d)
            rows.append(f"| {ch} | delay (s), step {size:.3g} {unit} = {key} the shipped MDF: mean (max); "
                        f"detected | {cells} | {rc} |")
        if mdf.get("bag") is not None:
            amp = [None if (mdf[w] or {}).get(ch) is None else mdf[w][ch]["amplitude"] for w in who]
            rc = ratio_cells(amp, "mdf", ch)
            if ch == "speed":
                cells = " | ".join("—" if x is None else f"{x:.3g} ({x * RPM_PER_RAD_S:.3g} rpm)" for x in amp)
            else:
                cells = " | ".join(fmt(x) for x in amp)
            rows.append(f"| {ch} | minimal detectable step ({unit}; within 5 s on every held-out bag) | "
                        f"{cells} | {rc} |")
    fa = results["false_alarms"]
    cells = " | ".join(f"{fa[w]['alarms']} in {fa[w]['hours'] * 60:.3g} min" for w in who)
    dashes = " | ".join("—" for _ in ratio_heads)
    rows.append(f"| all | false alarms, held-out fault-free bags | {cells} | {dashes} |")
    cells = " | ".join(" / ".join(str(n) for n in results[w].get("false_alarms_with_faults", [])) for w in who)
    rows.append(f"| all | alarms outside the fault windows (+2 s) in the runs with faults, "
                f"{' / '.join(f'{m:g}x' for m in results['multiples'])} | {cells} | {dashes} |")
    out = {"bag_built": ratios, "diagnostic_bag_observer_shipped_evaluation": diag_ratios}
    if i_fix is not None:
        out["bag_built_fixed"] = fixed_ratios
    return head + "\n" + "\n".join(rows), out


def _summaries(report: Mapping) -> list[dict]:
    s = report["summary"]
    return [{"mean": d["mean"], "max": d["max"], "detected": det, "isolated": iso, "runs": s["runs"]}
            for d, det, iso in zip(s["delay_s"], s["detected"], s["isolated"])]


def main(argv: Sequence[str] | None = None) -> int:
    from fdi_monitor.cli import main as cli

    ap = argparse.ArgumentParser(prog="python -m dfim_fdi.bag_rebuild",
                                 description="Rebuild the DFIM monitor from bags recorded through the simulator and "
                                             "recorder nodes (identify bag, design pi, calibrate) and score it against "
                                             "the shipped monitor with fdi-monitor validate on held-out bags.",
                                 epilog="docs/dfim_from_bags.md", formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True, type=Path, help="output directory (bags/, models, reports, table.md)")
    ap.add_argument("--minutes", type=float, default=10.0,
                    help="held-out fault-free minutes, and as many for calibration, in 90 s bags (default 10)")
    ap.add_argument("--far", type=float, default=0.1, help="calibration target, alarms per hour (default 0.1)")
    ap.add_argument("--threshold", choices=("activity", "fixed"), default="activity",
                    help="calibrate --threshold of the bag-built monitor (default activity)")
    ap.add_argument("--activity-tau", type=float, default=0.05,
                    help="calibrate --tau with activity thresholds: low pass of the fault signal, s (0.05, the "
                         "shipped monitor's)")
    ap.add_argument("--tau", type=float, default=0.1, help="calibrate --tau with fixed thresholds, s (0.1)")
    ap.add_argument("--no-fixed", action="store_true",
                    help="with --threshold activity, do not also calibrate and score the fixed-threshold monitor")
    ap.add_argument("--quick", action="store_true",
                    help="short bags (24 s identification, 20 s calibration and held-out), 2 clusters, no "
                         "minimal-detectable search: the end-to-end test")
    ap.add_argument("--no-mdf", action="store_true", help="skip the minimal-detectable-step search")
    a = ap.parse_args(argv)
    try:
        plan = plan_for(a.minutes, a.quick)
    except ValueError as exc:
        print(f"python -m dfim_fdi.bag_rebuild: {exc}", file=sys.stderr)
        return 2
    mdf = plan.mdf and not a.no_mdf
    multiples = (20.0,) if plan.quick else MULTIPLES
    out = a.out
    out.mkdir(parents=True, exist_ok=True)
    times: dict[str, float] = {}
    t0 = time.monotonic()
    say = lambda m: print(m, flush=True)  # noqa: E731
    say(f"[bag_rebuild] ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '(random)')}, "
        f"{'quick' if plan.quick else f'{a.minutes:g} held-out minutes'}; output {out}")
    try:
        bags = record_bags(out / "bags", plan, say)
    except RuntimeError as exc:
        print(f"python -m dfim_fdi.bag_rebuild: recording failed: {exc}", file=sys.stderr)
        return 1
    times["record_s"] = time.monotonic() - t0

    def run(name: str, args: list[str]) -> int:
        say(f"[bag_rebuild] $ fdi-monitor {shlex.join(args)}")
        t = time.monotonic()
        rc = cli(args)
        times[f"{name}_s"] = times.get(f"{name}_s", 0.0) + time.monotonic() - t
        if rc != 0:
            print(f"python -m dfim_fdi.bag_rebuild: {name} failed with exit code {rc}", file=sys.stderr)
        return rc

    model, gains, monitor = out / "dfim_bag_model.yaml", out / "dfim_bag_gains.yaml", out / "dfim_bag_monitor.yaml"
    fixed_monitor = out / "dfim_bag_monitor_fixed.yaml"
    tau = a.activity_tau if a.threshold == "activity" else a.tau

    def calibrate_args(model_path: Path, gains_path: Path, kind: str, out_path: Path) -> list[str]:
        return ["calibrate", "--model", str(model_path), "--gains", str(gains_path), "--bags", *bags["calibration"],
                "--far", f"{a.far:g}", "--threshold", kind,
                "--tau", f"{(a.activity_tau if kind == 'activity' else a.tau):g}", "--block", f"{plan.block_s:g}",
                "--out", str(out_path)]
    score_fixed = a.threshold == "activity" and not a.no_fixed
    ident = ["identify", "bag", *bags["identification"], "--inputs", *INPUTS, "--outputs", *OUTPUTS,
             "--input-names", "f_r", "--input-units", "Hz", "--output-names", *CHANNELS,
             "--output-units", *TOPIC_UNITS, *IDENTIFY_OPTIONS, "--out", str(model),
             "--report", str(out / "identify.json")]
    if bags["validation"]:
        ident += ["--validation-bags", *bags["validation"]]
    if plan.target_clusters:
        ident += ["--target-clusters", str(plan.target_clusters)]
    steps = [("identify", ident),
             ("design", ["design", "pi", "--model", str(model), "--out", str(gains)]),
             ("calibrate", calibrate_args(model, gains, a.threshold, monitor))]
    if score_fixed:
        steps.append(("calibrate", calibrate_args(model, gains, "fixed", fixed_monitor)))
    for name, args in steps:
        if run(name, args) != 0:
            return 1
    shipped = shipped_monitor_in_topic_units(out)
    eq = check_equivalence(shipped, bags["heldout"][0], seconds=min(20.0, plan.bag_s))
    say(f"[bag_rebuild] shipped monitor in rad/s: {shipped}; same statistic as the rpm original on "
        f"{eq['samples']} samples (max relative difference {eq['max_relative_difference']:.2g}), "
        f"detections identical: {eq['detections_identical']}")
    if not eq["detections_identical"] or eq["max_relative_difference"] > 1e-6:
        print("python -m dfim_fdi.bag_rebuild: the rad/s shipped monitor differs from the original", file=sys.stderr)
        return 1
    # the shipped model with the workflow's gains and evaluation: separates what the model
    # contributes to the gap from what the evaluation (fixed vs activity-adaptive thresholds) does
    mid_gains, mid = out / "shipped_model_gains.yaml", out / "shipped_model_workflow_monitor.yaml"
    si_model = out / "shipped_multimodel_si.yaml"
    for name, args in (("design", ["design", "pi", "--model", str(si_model), "--out", str(mid_gains)]),
                       ("calibrate", calibrate_args(si_model, mid_gains, a.threshold, mid))):
        if run(name, args) != 0:
            return 1
    adaptive = with_shipped_evaluation(monitor, bags["calibration"] if len(bags["calibration"]) > 1
                                       else bags["calibration"] + bags["identification"],
                                       out / "dfim_bag_monitor_shipped_evaluation.yaml")
    say(f"[bag_rebuild] diagnostic: {adaptive} (bag-built observer, the shipped evaluation recipe)")
    held = bags["heldout"]
    end = plan.bag_s
    results: dict = {"plan": plan.__dict__, "bags": bags, "multiples": list(multiples), "equivalence": eq,
                     "far_target_per_hour": a.far, "threshold": a.threshold, "tau": tau,
                     "tau_fixed": a.tau if score_fixed else None, "shipped_mdf_si": list(SHIPPED_MDF_SI),
                     "false_alarms": {}, "mdf": {}}
    scored = [("bag", monitor)] + ([("bag_fixed", fixed_monitor)] if score_fixed else []) + \
        [("bag_adaptive", adaptive), ("shipped_model", mid), ("shipped", shipped)]
    for who, path in scored:
        results[who] = {"delays": {}, "monitor": str(path)}
        # fault-free pass: validate needs an injection; a zero step over the last 0.5 s
        rep = out / f"validate_{who}_faultfree.json"
        if run("validate", ["validate", "--monitor", str(path), "--bags", *held, "--inject",
                            f"speed:step:0:{end - 0.5:g}:{end:g}", "--no-mdf", "--report", str(rep)]) != 0:
            return 1
        s = json.loads(rep.read_text())["summary"]
        results["false_alarms"][who] = {"alarms": s["false_alarms"], "hours": s["false_alarm_hours"]}
        for k, mult in enumerate(multiples):
            rep = out / f"validate_{who}_{mult:g}x.json"
            args = ["validate", "--monitor", str(path), "--bags", *held, "--inject",
                    *injection_arguments(mult, plan.windows), "--report", str(rep)]
            if not (mdf and k == 0):
                args.append("--no-mdf")
            if run("validate", args) != 0:
                return 1
            r = json.loads(rep.read_text())
            results[who]["delays"][f"{mult:g}x"] = _summaries(r)
            results[who].setdefault("false_alarms_with_faults", []).append(r["summary"]["false_alarms"])
            if mdf and k == 0:
                results["mdf"][who] = r.get("minimal_detectable_step")
    if not mdf:
        results["mdf"] = {w: None for w, _ in scored}
    table, ratios = comparison_table(results)
    results["ratios"] = ratios
    times["total_s"] = time.monotonic() - t0
    results["wall_s"] = {k: round(v, 1) for k, v in times.items()}
    (out / "results.json").write_text(json.dumps(results, indent=2))
    (out / "table.md").write_text(table + "\n")
    say("")
    say(table)
    say("")
    for label, key in (("bag-built", "bag_built"), ("bag-built fixed", "bag_built_fixed"),
                       ("diagnostic", "diagnostic_bag_observer_shipped_evaluation")):
        if key not in ratios:
            continue
        flat = [v for ch in ratios[key].values() for v in ch.values()]
        worst = max((v for v in flat if v is not None), default=None)
        say(f"[bag_rebuild] {label}/shipped: worst ratio {('—' if worst is None else f'{worst:.3g}')} "
            f"(target ≤ 1.5), {sum(v is None for v in flat)} of {len(flat)} undefined (not detected)")
    say(f"[bag_rebuild] wall times {results['wall_s']}; wrote {out / 'table.md'}, {out / 'results.json'}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
