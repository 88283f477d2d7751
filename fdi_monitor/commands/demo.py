"""``fdi-monitor demo PLANT --out DIR [--duration S]``: the whole job, one command.

1. starts the recorder, the observer and the simulator as three OS processes talking over
   DDS on loopback (``fdi-monitor launch`` machinery, the plant's shipped parameters file);
2. runs the plant's demo fault scenario (its registration's ``demo.fault_spec``) for
   ``--duration`` simulated seconds, then stops every node cleanly (SIGINT; the recorder
   closes its bag);
3. replays the recorded bag offline through the observer core (batch path) and checks that
   the replay reproduces the live outputs and flags sample for sample;
4. evaluates the run (detection delay, false alarms, missed detections, isolation accuracy,
   fault-estimate NRMSE per channel) and writes the report.

Leaves in DIR: ``recorded_bag/`` (rosbag2 MCAP directory), ``replay_bag/`` (the replay's
output bag), ``summary.json``, ``report.md``, ``*.png`` and ``logs/<node>.log``.  An
existing, non-empty DIR is refused unless ``--force`` is given (then only those entries
are replaced).  While the nodes run, a heartbeat line on stderr says how far the simulator
is; the demo ends with one verdict line.
"""
from __future__ import annotations

import json
import re
import sys
import time
from pathlib import Path

#: What the demo writes into --out (and removes there with --force; nothing else).
OUTPUTS = ("recorded_bag", "replay_bag", "summary.json", "report.md", "*.png", "logs")
HEARTBEAT_S = 5.0
IDLE_EXIT_S = 6.0
_PROGRESS = re.compile(r"progress: (\d+) samples, t = ([0-9.]+) s simulated, ([0-9.]+) samples/s")

def register(subparsers) -> None:
    p = subparsers.add_parser("demo", help="simulate, monitor, record, replay, evaluate, report",
                              description=__doc__)
    from fdi_monitor.plants import plant_names

    p.add_argument("plant", choices=plant_names(), help="registered plant to run")
    p.add_argument("--out", required=True,
                   help="output directory (refused when it exists and is not empty, unless --force)")
    p.add_argument("--force", action="store_true",
                   help="replace the demo's outputs in an existing --out")
    p.add_argument("--duration", type=float, default=None,
                   help="simulated seconds (default: the plant's demo duration)")
    p.add_argument("--realtime-factor", type=float, default=None,
                   help="simulated seconds per wall second (default: the plant's demo setting)")
    p.add_argument("--seed", type=int, default=None, help="plant seed (default: parameters file)")
    p.add_argument("--monitor", default=None,
                   help="monitor file for the observer (default: the parameters file's, i.e. the "
                        "shipped config/<plant>_monitor.yaml)")
    p.add_argument("--grace", type=float, default=5.0,
                   help="seconds after a fault ends still counted as its detection window (default 5)")
    p.set_defaults(func=run)


def fault_spec(plant: str, duration: float) -> str:
    """The demo's fault scenario of a registered plant as the simulator's ``faults`` parameter."""
    from fdi_monitor.plants import get_plant

    return get_plant(plant).demo["fault_spec"](float(duration))


def run(args) -> int:
    from fdi_monitor.commands.launch import Stack
    from fdi_monitor.replay import compare_outputs, replay_bag
    from fdi_monitor.report import summary_of, load_run, summary_table, write_figures

    from fdi_monitor.plants import get_plant

    plant = args.plant
    demo = get_plant(plant).demo
    duration = float(args.duration if args.duration is not None else demo.get("duration", 60.0))
    rtf = float(args.realtime_factor if args.realtime_factor is not None
                else demo.get("realtime_factor", 1.0))
    if not duration > 0:
        print("error: --duration must be > 0", file=sys.stderr)
        return 2
    if not rtf > 0:
        print("error: --realtime-factor must be > 0", file=sys.stderr)
        return 2
    from fdi_monitor.commands._checks import claim_output
    from fdi_monitor.resources import user_file

    monitor = str(user_file(args.monitor, "--monitor")) if args.monitor else None
    out = claim_output(args.out, args.force, ours=OUTPUTS)
    out.mkdir(parents=True, exist_ok=True)
    bag, rbag = out / "recorded_bag", out / "replay_bag"
    t_start = time.monotonic()
    # wait_timeout_s: on a cold machine the observer's imports and JIT warm-up take seconds;
    # the simulator must not start before observer and recorder are listening
    sim = {"duration_s": duration, "realtime_factor": rtf, "faults": fault_spec(plant, duration),
           "wait_timeout_s": 90.0, "start_delay_s": 2.0}
    if args.seed is not None:
        sim["seed"] = int(args.seed)
    obs = {"monitor_file": monitor} if monitor else {}
    # the observer exits once it has drained its input; on a loaded machine a stalled
    # simulator can be silent for seconds mid-run, so the silence that ends it is long.
    # The demo proves live == replay, which needs every sample monitored: its input-lag guard
    # is off (on rclpy the observer falls more than 1 s behind a 1 kHz stream and would drop)
    live_obs = dict(obs, idle_exit_s=IDLE_EXIT_S, max_input_lag_s=0.0)
    stack = Stack(plant, sim_params=sim, obs_params=live_obs, record=bag, log_dir=out / "logs")
    from fdi_monitor import runtime

    # the nodes choose their backend as this process does (same environment)
    print(f"[demo] {plant}: {duration:g} s simulated at ×{rtf:g} real time; recorder, observer and "
          f"simulator as 3 processes (ROS_DOMAIN_ID={stack.env['ROS_DOMAIN_ID']}, loopback); "
          f"{runtime.describe_backend()}", flush=True)
    print(f"[demo] faults: {describe_faults(plant, sim['faults'])}", flush=True)
    stack.start()
    beat = _Heartbeat(out / "logs" / "simulator.log", duration, t_start)
    try:
        code = stack.wait_simulator(timeout=duration / rtf + 180.0, on_tick=beat)
    except RuntimeError as exc:
        stack.stop(settle_s=0.0)
        print(f"[demo] error: {exc}", file=sys.stderr)
        return 1
    codes = stack.stop(drain_timeout_s=60.0)
    t_live = time.monotonic() - t_start
    bad = {k: v for k, v in codes.items() if v not in (0,)}
    if code is None or bad:
        print(f"[demo] error: node exit codes {codes} (logs in {out / 'logs'})", file=sys.stderr)
        return 1
    print(f"[demo] live run done in {t_live:.1f} s; nodes exited cleanly", flush=True)
    from fdi_monitor.bag import BagReader
    from fdi_monitor.pipeline.config import preset_parameters

    measurement = preset_parameters(plant)["measurement_topic"]
    recorded = BagReader(bag).topics.get(measurement)
    if recorded is None or recorded.message_count == 0:
        print(f"[demo] error: the recorder got no message on {measurement} although the simulator "
              f"published (the nodes did not reach each other over DDS); see {out / 'logs'}",
              file=sys.stderr)
        return 1

    t0 = time.monotonic()
    res = replay_bag(bag, rbag, preset=plant, params=obs,
                     progress=lambda line: print(f"[demo] replay: {line}", flush=True))
    cmp = compare_outputs(bag, rbag, plant)
    t_replay = time.monotonic() - t0
    print(f"[demo] replay: {res.t_ns.size} samples in {t_replay:.1f} s; live == replay: "
          f"{'yes' if cmp['identical'] else 'NO'} (max |diff| "
          f"{max(cmp['max_abs_diff'].values()):.3g}, diagnostics identical: {cmp['diagnostics_identical']})",
          flush=True)

    run_data = load_run(bag, plant, rbag)
    summary = summary_of(run_data, bag, rbag, args.grace)
    summary["live_vs_replay"] = cmp
    summary["replay_counters"] = {k: int(v) for k, v in res.counts.items()}
    summary["demo"] = {"duration_s": duration, "realtime_factor": rtf, "wall_live_s": round(t_live, 2),
                       "wall_replay_s": round(t_replay, 2), "node_exit_codes": codes,
                       "faults": sim["faults"]}
    counts = {name: t.message_count for name, t in BagReader(bag).topics.items()}
    from fdi_monitor.pipeline.config import preset_parameters

    diag_topic = preset_parameters(plant)["diagnostics_topic"]
    summary["recorded_message_counts"] = counts
    figures = write_figures(run_data, out)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    from fdi_monitor.report import write_report

    extra = ("## Live vs replay\n\n"
             f"- samples live {cmp['samples_live']}, replay {cmp['samples_replay']}, compared "
             f"{cmp['samples_compared']}\n- max |live − replay| per output: "
             + ", ".join(f"{k} {v:.3g}" for k, v in cmp["max_abs_diff"].items())
             + f"\n- diagnostics identical: {cmp['diagnostics_identical']} "
               f"({cmp['diagnostics_live']} arrays compared of {counts.get(diag_topic, 0)} recorded on "
               f"{diag_topic}: the others are STALE statuses and timer reports, published while no "
               f"sample arrives — before the first and after the last one — which describe "
               f"silence, not samples, and have no counterpart in a replay)\n- recorded messages: "
             + ", ".join(f"`{k}` {v}" for k, v in sorted(counts.items())))
    write_report(bag, out, plant, rbag, summary=summary, grace_s=args.grace, extra=extra,
                 run=run_data, figures=figures)
    print()
    print(summary_table(summary, markdown=False))
    print()
    print(f"[demo] total {time.monotonic() - t_start:.1f} s; wrote {out}/summary.json, report.md, "
          f"*.png, recorded_bag/, replay_bag/")
    ok, line = verdict(summary, cmp)
    print(line, flush=True)
    return 0 if cmp["identical"] else 1


class _Heartbeat:
    """Called by :meth:`Stack.wait_simulator` ~10×/s; every ``HEARTBEAT_S`` prints one line
    on stderr from the simulator's latest ``progress:`` log line."""

    def __init__(self, sim_log: Path, duration: float, t_start: float):
        self.sim_log, self.duration, self.t_start = sim_log, duration, t_start
        self.next = time.monotonic() + HEARTBEAT_S

    def __call__(self) -> None:
        now = time.monotonic()
        if now < self.next:
            return
        self.next = now + HEARTBEAT_S
        print(heartbeat_line(self.sim_log, self.duration, now - self.t_start), file=sys.stderr, flush=True)


def heartbeat_line(sim_log: Path, duration: float, wall_s: float) -> str:
    """``[demo] live 25 s: 12000 samples, t = 12.0 of 60 s simulated (20 %), 950 samples/s``,
    from the last ``progress:`` line of the simulator's log (before it: still starting)."""
    try:
        text = Path(sim_log).read_text(errors="replace")
    except OSError:
        text = ""
    found = _PROGRESS.findall(text)
    if not found:
        state = "simulator publishing" if "simulator:" in text else \
            "starting the nodes (imports, kernel warm-up, discovery)"
        return f"[demo] live {wall_s:.0f} s: {state}"
    k, t, rate = found[-1]
    pct = 100.0 * float(t) / duration if duration > 0 else 0.0
    return (f"[demo] live {wall_s:.0f} s: {int(k)} samples, t = {float(t):.1f} of {duration:g} s "
            f"simulated ({pct:.0f} %), {float(rate):.0f} samples/s")


def describe_faults(plant: str, faults_text: str) -> str:
    """The fault scenario in words, each amplitude in the plant's unit and in the topics'
    unit: ``speed step 10 rpm (1.05 rad/s on the topics) 15–25 s; ...``."""
    from fdi_monitor.pipeline.config import preset_parameters
    from fdi_monitor.pipeline.mapping import unit_factor
    from fdi_monitor.pipeline.simulation import parse_faults
    from fdi_monitor.plants import get_plant

    faults = parse_faults(faults_text)
    if not isinstance(faults, dict):
        return f"{faults} (a scenario the plant's simulator knows by name)"
    spec = get_plant(plant)
    obs = preset_parameters(plant)
    model_units = list(obs.get("model_fault_units") or [])
    topic_units = list(obs.get("fault_units") or spec.fault_units)
    parts = []
    for name, f in faults.items():
        if not isinstance(f, dict):
            parts.append(f"{name}: {f}")
            continue
        j = list(spec.channels).index(name) if name in spec.channels else None
        amp = f.get("amplitude")
        if amp is None and isinstance(f.get("slope"), (int, float)):
            amp = f["slope"]
            size = "slope "
        else:
            size = ""
        unit = ""
        if j is not None and j < len(topic_units):
            mu = model_units[j] if j < len(model_units) else topic_units[j]
            tu = topic_units[j]
            per = "/s" if size else ""
            if isinstance(amp, (int, float)) and mu != tu:
                k = unit_factor(tu, mu)    # model = k · topic
                unit = f" {mu}{per} ({amp / k:.3g} {tu}{per} on the topics)"
            else:
                unit = f" {tu}{per}"
        end = f.get("end")
        when = (f", {float(f['start']):.4g}–{'∞' if end is None else format(float(end), '.4g')} s"
                if "start" in f else "")
        amp_text = f"{amp:.4g}" if isinstance(amp, float) else str(amp)
        parts.append(f"{name} {f.get('type', '?')} {size}{amp_text}{unit}{when}")
    return "; ".join(parts)


def verdict(summary: dict, cmp: dict) -> tuple[bool, str]:
    """One line: what passed and what did not (live == replay, every fault window detected,
    no false alarm)."""
    chans = summary.get("channels", {})
    missed = [c for c, m in chans.items() if m.get("missed_detections")]
    false = {c: m["false_alarms"] for c, m in chans.items() if m.get("false_alarms")}
    windows = sum(int(m.get("fault_windows") or 0) for m in chans.values())
    good, bad = [], []
    (good if cmp.get("identical") else bad).append("live == replay" if cmp.get("identical")
                                                   else "live and replay differ")
    if missed:
        bad.append(f"missed faults on {', '.join(missed)}")
    else:
        good.append(f"all {windows} fault windows detected")
    if false:
        bad.append("false alarms: " + ", ".join(f"{c} {n}" for c, n in false.items()))
    else:
        good.append("no false alarms")
    ok = not bad
    iso = [f"{c} {m['isolation_accuracy']:.3g}" for c, m in chans.items()
           if isinstance(m.get("isolation_accuracy"), (int, float))]
    line = (f"[demo] verdict: {'PASS' if ok else 'NOT ALL PASSED'} — "
            + "; ".join(good) + ("" if ok else " | failed: " + "; ".join(bad))
            + (f" | isolation accuracy (see report.md): {', '.join(iso)}" if iso else ""))
    return ok, line
