"""The own-plant workflow proven on the induction motor of paper [DFIM] section 6, through
nodes and bags only: ``python -m dfim_fdi.im_proof --out DIR [--quick]``.

1. **record** fault-free bags through the nodes (:mod:`dfim_fdi.im_bags`: the generic
   ``simulator`` node with ``plant:=im`` and the ``recorder`` node, separate OS processes
   over DDS on loopback): identification, validation, calibration and held-out bags, each
   its own realisation of load level (0–5 N·m) and series stator resistor (0–3 Ω per phase);
2. ``fdi-monitor identify bag`` (eight clusters requested: the paper's count);
3. ``fdi-monitor design pi``;
4. ``fdi-monitor calibrate`` for a target false-alarm rate (alarms per hour);
5. ``fdi-monitor validate`` on the held-out bags with the section 6 faults injected offline;
6. **live**: the generic ``observer`` node runs the calibrated monitor *from parameters only*
   (monitor file, topic/field mapping and units read from the monitor's recorded signal
   mapping; no plant package loaded) while the simulator plays the section 6 fault scenario
   on a held-out realisation and the recorder records inputs, outputs and ``/diagnostics``;
   the recorded bag is scored (delays, false alarms, Table 3 isolation) and compared with
   step 5 on the same realisation: the bench is open loop (V/f), so a sensor fault does not
   move the machine and live and offline injection must agree.

Section 6 scenario: current-sensor fault 14–21 s, speed-sensor fault 109–130 s (steps of
+0.55 A ≈ 20 % of the current and +6.28 rad/s = 60 rpm = 10 % of the speed: the paper gives
no amplitudes).  ``--quick`` shortens everything (20 s bags, two clusters, the scenario
compressed to 4–8 s and 12–17 s) for the test suite; ``--resume`` keeps the complete bags of
an interrupted run.

Every workflow step is a command of the ``fdi-monitor`` CLI and every node a separate
process; nothing reads the simulator except through the bags.  Writes ``DIR/summary.json``
and prints a table.
"""
from __future__ import annotations

import argparse
import json
import math
import shlex
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

from .im_bags import INPUTS, OUTPUTS, TRUTH_FAULT_TOPIC, TRUTH_OUTPUT_TOPIC, MEASUREMENT_TOPIC, INPUT_TOPIC, \
    faults_parameter, node_environment, record_bags

__all__ = ["Plan", "FULL", "QUICK", "observer_parameters", "observer_command_line", "run_live", "score_live",
           "main"]

OBSERVER_NAMESPACE = "/im/observer"


@dataclass(frozen=True)
class Plan:
    """Seeds, lengths and settings of one proof run.

    ``faults``: channel → (amplitude, start, end) of the section 6 steps (rad/s, A; s)."""

    duration: float
    ident: tuple[int, ...]
    valid: tuple[int, ...]
    calib: tuple[int, ...]
    heldout: tuple[int, ...]
    live_seed: int
    faults: Mapping[str, tuple[float, float, float]]
    clusters: int
    far: float
    block_s: float = 10.0
    skip: int | None = None
    extra_identify: tuple[str, ...] = field(default_factory=tuple)

    def injections(self) -> list[str]:
        """The faults as ``validate --inject`` arguments."""
        return [f"{ch}:step:{a:g}:{s:g}:{e:g}" for ch, (a, s, e) in self.faults.items()]

    def fault_specs(self) -> dict:
        """The faults as the simulator's ``faults`` mapping."""
        return {ch: {"type": "step", "amplitude": float(a), "start": float(s), "end": float(e)}
                for ch, (a, s, e) in self.faults.items()}


SECTION6 = {"i_s": (0.55, 14.0, 21.0), "speed": (6.28, 109.0, 130.0)}
FULL = Plan(duration=150.0, ident=(1, 2), valid=(3,), calib=tuple(range(101, 107)),
            heldout=tuple(range(201, 213)), live_seed=201, faults=SECTION6, clusters=8, far=0.1)
# seconds, not minutes: a smoke test of the chain, not a measurement
QUICK = Plan(duration=20.0, ident=(11,), valid=(12,), calib=(11, 12), heldout=(14,), live_seed=14,
             faults={"i_s": (0.6, 4.0, 8.0), "speed": (6.0, 12.0, 17.0)}, clusters=2, far=1.0, block_s=1.0,
             skip=500)


def observer_parameters(monitor_path: str | Path, namespace: str = OBSERVER_NAMESPACE) -> dict[str, Any]:
    """The generic ``observer`` node's parameters for a monitor built by the workflow.

    Everything comes from the monitor file: its recorded signal mapping (``provenance.io``:
    ``TOPIC.FIELD``, name and unit of every input and output) gives the topics, fields and
    units; the model was identified in the topics' units, so model and topic units agree.
    Outputs go to ``<namespace>/output_estimate|residual|fault_estimate|evaluation``.

    Raises
    ------
    ValueError
        The monitor has no signal mapping, or its outputs (or inputs) are on more than one
        topic (the observer reads one measurement and one input message type).
    """
    import yaml

    path = Path(monitor_path).resolve()
    doc = yaml.safe_load(path.read_text()) or {}
    io = (doc.get("provenance") or {}).get("io")
    if not io:
        raise ValueError(f"monitor {path}: no signal mapping (provenance `io`): not built by `fdi-monitor calibrate`")

    def one_topic(items, what):
        topics = {d["topic"] for d in items}
        if len(topics) != 1:
            raise ValueError(f"monitor {path}: the {what} are on {len(topics)} topics {sorted(topics)}; the observer "
                             f"node reads one {what[:-1]} topic")
        return topics.pop(), [d["field"] for d in items], [str(d.get("unit") or "1") for d in items]

    y_topic, y_fields, y_units = one_topic(io["outputs"], "outputs")
    u_topic, u_fields, u_units = one_topic(io["inputs"], "inputs")
    return {"monitor_file": str(path), "plant": "im",
            "measurement_topic": y_topic, "measurement_fields": y_fields,
            "measurement_units": y_units, "model_output_units": y_units,
            "input_topic": u_topic, "input_fields": u_fields, "input_units": u_units, "model_input_units": u_units,
            "fault_units": y_units, "model_fault_units": y_units,
            "estimate_topic": f"{namespace}/output_estimate", "residual_topic": f"{namespace}/residual",
            "fault_topic": f"{namespace}/fault_estimate", "evaluation_topic": f"{namespace}/evaluation"}


def observer_command_line(params: Mapping[str, Any]) -> str:
    """``observer --ros-args -p name:=value ...`` (the console script; ``ros2 run fdi_monitor
    observer`` takes the same arguments)."""
    words = ["observer", "--ros-args"]
    for k, v in params.items():
        text = json.dumps(list(v)) if isinstance(v, (list, tuple)) else str(v)
        words += ["-p", f"{k}:={text}"]
    return shlex.join(words)


def run_live(monitor_path: str | Path, bag: str | Path, seed: int, duration: float, faults: Mapping, *,
             env: dict | None = None, log_dir: str | Path | None = None) -> tuple[Path, dict]:
    """The live run: recorder, generic observer and simulator as three OS processes.

    The simulator (``plant:=im``, ``seed``, ``faults``) waits until observer and recorder
    subscribe, then publishes as fast as reliable delivery allows (stamps are simulation
    time; the observer computes from stamps only).  The observer exits once its input has
    been silent for ``idle_exit_s`` (everything processed and acknowledged), then the
    recorder is stopped with SIGINT and closes the bag.

    Returns
    -------
    (Path, dict)
        The recorded bag and the observer's parameters.

    Raises
    ------
    RuntimeError
        A node failed or timed out (named, with its last log line).
    """
    from fdi_monitor.commands.launch import NodeProcess, node_command

    bag = Path(bag)
    logs = Path(log_dir) if log_dir is not None else bag.parent / "logs"
    env = node_environment() if env is None else env
    obs = observer_parameters(monitor_path)
    topics = [MEASUREMENT_TOPIC, INPUT_TOPIC, TRUTH_OUTPUT_TOPIC, TRUTH_FAULT_TOPIC, obs["estimate_topic"],
              obs["residual_topic"], obs["fault_topic"], obs["evaluation_topic"], "/diagnostics"]
    recorder = NodeProcess("recorder", node_command("recorder", params={"output": str(bag), "topics": topics},
                                                    node_name="im_live_recorder"), logs / "live.recorder.log")
    # the simulator runs as fast as delivery allows, so the observer is behind by design, not
    # overloaded: its input-lag guard is off (every sample is monitored, as `validate` does)
    live_obs = dict(obs, idle_exit_s=2.0, max_input_lag_s=0.0)
    observer = NodeProcess("observer", node_command("observer", params=live_obs,
                                                    node_name="im_observer"), logs / "live.observer.log")
    simulator = NodeProcess("simulator", node_command("simulator", params={
        "plant": "im", "seed": int(seed), "faults": faults_parameter(faults), "duration_s": float(duration),
        "realtime_factor": 1000.0, "wait_for_subscribers": 2, "wait_for_truth_subscribers": 1,
        "wait_timeout_s": 90.0, "start_delay_s": 0.5, "linger_s": 0.2}), logs / "live.simulator.log")
    nodes = (recorder, observer, simulator)
    for n in nodes:
        n.start(env)
    samples = int(round(duration / 2e-3))
    try:
        deadline = time.monotonic() + 180.0 + 0.01 * samples      # 10 ms per sample: a loaded machine
        while observer.alive():
            for n in (recorder, simulator):
                if not n.alive() and n.proc.returncode != 0:
                    raise RuntimeError(f"{n.name} exited with code {n.proc.returncode}: {n.last_line() or 'no output'}"
                                       f" (log {n.log_path})")
            if not recorder.alive():
                raise RuntimeError(f"recorder exited early: {recorder.last_line() or 'no output'}")
            if time.monotonic() > deadline:
                raise RuntimeError(f"live run still going after {deadline:.0f} s (logs in {logs})")
            time.sleep(0.2)
        for n in (simulator, observer, recorder):
            code = n.stop()
            if code != 0:
                raise RuntimeError(f"{n.name} exited with code {code}: {n.last_line() or 'no output'} "
                                   f"(log {n.log_path})")
    finally:
        for n in nodes:
            if n.alive():
                n.stop(timeout=10.0)
    return bag, obs


def score_live(bag: str | Path, obs: Mapping[str, Any], grace_s: float = 2.0) -> dict:
    """Per channel: detection delay, false alarms, missed windows, Table 3 isolation (the
    fraction of the fault window whose isolated set is exactly the faulty sensor) and the
    fault estimate's NRMSE, from the recorded ``/diagnostics`` and outputs
    (:func:`fdi_monitor.report.load_run`, :func:`fdi_monitor.report.evaluate_run`); the
    truth is the simulator's fault topic."""
    from fdi_monitor.report import evaluate_run, load_run

    import numpy as np

    run = load_run(bag, "im", observer_params=dict(obs))
    metrics = evaluate_run(run, grace_s=grace_s)
    # a message the recorder received twice (same stamp and payload) is one sample
    stamps, first = np.unique(run.t_ns, return_index=True)
    return {"samples": int(stamps.size), "outputs": int(run.has_output[first].sum()),
            "duplicate_truth_messages": int(run.t_ns.size - stamps.size), "channels": metrics,
            "counters": dict(run.diag_counts)}


def _cli(args: Sequence[str], times: dict, name: str) -> None:
    from fdi_monitor.cli import main as cli

    print(f"$ fdi-monitor {shlex.join(args)}", flush=True)
    t = time.perf_counter()
    rc = cli(list(args))
    times[f"{name}_s"] = round(time.perf_counter() - t, 1)
    if rc != 0:
        raise SystemExit(f"{name} failed with exit code {rc}")


def _fmt(v, nd=3) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return f"{v:.{nd}g}" if isinstance(v, float) else str(v)


def table(summary: Mapping) -> str:
    """The proof's result table (plain text, one row per claim)."""
    ident, cal, val, live = summary["identify"], summary["calibrate"], summary["validate"], summary["live"]
    rows = [("identify bag", f"{ident['n_models']} local models (requested {ident['requested_clusters']}); "
             f"validation NRMSE free run multi-model {ident['free_run']['multimodel']} vs global "
             f"{ident['free_run']['global']}", "8 clusters, 8 local models"),
            ("calibrate", f"thresholds {cal['thresholds']} for {cal['far']}/h; leave-one-bag-out "
             f"{cal['cv_alarms']} alarms in {cal['cv_hours']:.3g} h, 95 % CI {cal['cv_ci95']}/h", "-"),
            ("validate (offline injection)", f"{val['runs']} held-out bags, {val['false_alarms']} false alarms in "
             f"{val['false_alarm_hours']:.3g} h; " + "; ".join(
                 f"{d['channel']} detected {d['detected']}/{val['runs']} isolated {d['isolated']}/{val['runs']} "
                 f"delay mean {_fmt(d['mean'])} s max {_fmt(d['max'])} s" for d in val["faults"]),
             "both faults detected, each residual sensitive to one sensor (Table 3)"),
            ("minimal detectable step", ", ".join(f"{ch} {_fmt(a)}" for ch, a in
                                                   val["minimal_detectable_step"].items()) or "not searched", "-")]
    for ch, m in live["channels"].items():
        lo = live["offline_same_seed"].get(ch, {})
        rows.append((f"live, observer node: {ch}",
                     f"delay {_fmt(m['detection_delay_s'])} s (offline on the same bag: {_fmt(lo.get('delay_s'))} s), "
                     f"missed {m['missed_detections']}, false alarms {m['false_alarms']}, isolation decisions in the "
                     f"window naming {ch} alone (Table 3) {_fmt(m['isolation_accuracy'])}, estimate NRMSE "
                     f"{_fmt(m['estimate_nrmse'])}",
                     live["paper"].get(ch, "-")))
    width = max(len(r[0]) for r in rows)
    lines = [f"{'step':<{width}} | result | paper [DFIM] section 6"]
    lines += [f"{a:<{width}} | {b} | {c}" for a, b, c in rows]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m dfim_fdi.im_proof", description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True, type=Path, help="output directory (bags, model, monitor, reports)")
    ap.add_argument("--quick", action="store_true", help="20 s bags, 2 clusters: the test suite's version")
    ap.add_argument("--no-mdf", action="store_true", help="skip the minimal-detectable-fault search of validate")
    ap.add_argument("--resume", action="store_true", help="keep the complete bags already in OUT/bags")
    a = ap.parse_args(argv)
    plan = QUICK if a.quick else FULL
    out = a.out
    bags = out / "bags"
    env = node_environment()
    times: dict[str, float] = {}
    print(f"[im_proof] nodes as OS processes on ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']} (loopback); "
          f"{len(set(plan.ident + plan.valid + plan.calib + plan.heldout))} fault-free bags of {plan.duration:g} s",
          flush=True)
    t0 = time.perf_counter()
    recorded: dict[int, str] = {}

    def bags_of(seeds, prefix):
        new = [s for s in seeds if s not in recorded]
        for s, p in zip(new, record_bags(bags, new, plan.duration, prefix=prefix, env=env, reuse=a.resume,
                                         progress=lambda m: print(f"[im_proof] {m}", flush=True))):
            recorded[s] = str(p)
        return [recorded[s] for s in seeds]

    ident, valid = bags_of(plan.ident, "ident"), bags_of(plan.valid, "valid")
    calib, held = bags_of(plan.calib, "calib"), bags_of(plan.heldout, "heldout")
    times["record_s"] = round(time.perf_counter() - t0, 1)
    model, gains, monitor = out / "im_model.yaml", out / "im_gains.yaml", out / "im_monitor.yaml"
    _cli(["identify", "bag", *ident, "--validation-bags", *valid, "--inputs", *INPUTS, "--outputs", *OUTPUTS,
          "--input-names", "f", "--input-units", "Hz", "--output-names", "speed", "i_s",
          "--output-units", "rad/s", "A", "--target-clusters", str(plan.clusters),
          *(["--skip", str(plan.skip)] if plan.skip is not None else []),
          "--out", str(model), "--report", str(out / "identify.json"), "--plots", str(out / "plots")], times, "identify")
    _cli(["design", "pi", "--model", str(model), "--out", str(gains)], times, "design")
    _cli(["calibrate", "--model", str(model), "--gains", str(gains), "--bags", *calib, "--far", f"{plan.far:g}",
          "--block", f"{plan.block_s:g}", "--out", str(monitor)], times, "calibrate")
    _cli(["validate", "--monitor", str(monitor), "--bags", *held, "--inject", *plan.injections(),
          "--report", str(out / "validate.json"), "--plots", str(out / "plots"),
          *(["--no-mdf"] if a.no_mdf else [])], times, "validate")
    obs = observer_parameters(monitor)
    print(f"[im_proof] live run, seed {plan.live_seed}, faults {faults_parameter(plan.fault_specs())}:\n"
          f"$ recorder --ros-args -p output:={out / 'live_bag'} -p topics:=[...]\n$ {observer_command_line(obs)}\n"
          f"$ simulator --ros-args -p plant:=im -p seed:={plan.live_seed} -p duration_s:={plan.duration:g} "
          f"-p faults:={shlex.quote(faults_parameter(plan.fault_specs()))}", flush=True)
    if a.resume and (out / "live_bag").exists():
        import shutil

        shutil.rmtree(out / "live_bag")      # this script's own output of the interrupted run
    t = time.perf_counter()
    live_bag, obs = run_live(monitor, out / "live_bag", plan.live_seed, plan.duration, plan.fault_specs(),
                             env=env, log_dir=bags / "logs")
    times["live_s"] = round(time.perf_counter() - t, 1)
    live = score_live(live_bag, obs)
    summary = _summary(plan, out, live, obs)
    summary["wall_s"] = times
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=float))
    print()
    print(table(summary))
    print(f"\n[im_proof] wall times {times}; wrote {out / 'summary.json'}")
    return 0


def _summary(plan: Plan, out: Path, live: dict, obs: dict) -> dict:
    ident = json.loads((out / "identify.json").read_text())
    cal = json.loads((out / "im_monitor.json").read_text())
    val = json.loads((out / "validate.json").read_text())
    nr = ident["nrmse"]["free_run"]
    ach = cal["cross_validation"]["achieved"]
    vs = val["summary"]
    faults = [{"channel": inj["channel"], "detected": det, "isolated": iso, "mean": d["mean"], "max": d["max"]}
              for inj, det, iso, d in zip(val["injections"], vs["detected"], vs["isolated"], vs["delay_s"])]
    # offline validation of the live run's realisation, fault by fault
    same = next((b for b in val["per_bag"] if Path(b["bag"]).name.endswith(f"_{plan.live_seed}")), None)
    offline = {f["channel"]: f for f in (same or {}).get("faults", [])}
    live["offline_same_seed"] = {ch: {"delay_s": f["delay_s"], "isolated_fraction": f["isolated_fraction"]}
                                 for ch, f in offline.items()}
    live["paper"] = {"speed": f"fault {plan.faults['speed'][1]:g}–{plan.faults['speed'][2]:g} s "
                              "(paper: 109–130 s); detected and isolated, no delay given",
                     "i_s": f"fault {plan.faults['i_s'][1]:g}–{plan.faults['i_s'][2]:g} s "
                            "(paper: 14–21 s); detected and isolated, no delay given"}
    live["observer_parameters"] = obs
    return {"plan": {"duration_s": plan.duration, "ident": plan.ident, "valid": plan.valid, "calib": plan.calib,
                     "heldout": plan.heldout, "live_seed": plan.live_seed, "faults": plan.fault_specs(),
                     "far_per_hour": plan.far},
            "identify": {"n_models": ident["model"]["n_models"], "requested_clusters": plan.clusters,
                         "free_run": {k: {c: round(v, 4) for c, v in nr[k].items()} for k in ("multimodel", "global")},
                         "one_step": {k: {c: round(v, 5) for c, v in ident["nrmse"]["one_step"][k].items()}
                                      for k in ("multimodel", "global")}},
            "calibrate": {"far": plan.far, "thresholds": [round(h, 4) for h in cal["thresholds"]],
                          "cv_alarms": ach.get("alarms"), "cv_hours": ach.get("hours", float("nan")),
                          "cv_ci95": [round(x, 3) for x in ach.get("ci95_per_hour", [])]},
            "validate": {"runs": vs["runs"], "false_alarms": vs["false_alarms"],
                         "false_alarm_hours": vs["false_alarm_hours"], "faults": faults,
                         "minimal_detectable_step": {ch: (m or {}).get("amplitude") for ch, m in
                                                     (val.get("minimal_detectable_step") or {}).items()}},
            "live": live}


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
