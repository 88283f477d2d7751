"""``fdi-monitor calibrate --model MODEL.yaml --gains GAINS.yaml --bags BAG... --far PER_HOUR
--out MONITOR.yaml [--report REPORT.json] [--tau 0.1] [--threshold fixed|activity]``.

Thresholds of the PI-multiobserver monitor from fault-free bags for a target false-alarm
rate (alarms per hour), extrapolated by a Gumbel fit of block maxima and checked by
leave-one-bag-out cross-validation (achieved rate and its exact Poisson 95 % interval in the
report).  ``--threshold fixed`` (default): one constant per channel.  ``--threshold activity``:
``h_j(k) = base_j + gain_j·a_j(k)``, rising with the input activity ``a_j`` (largest rate of
change of the smoothed ``--activity-inputs``, peak-held with a decay chosen per channel from
``--decay-grid``): the envelope is fitted above the fault-free statistic and scaled to the
target rate.  The bags are read with the signal mapping recorded in the model by
``fdi-monitor identify bag`` (fdi_monitor.workflow.calibrate).
"""
from __future__ import annotations

import argparse
from pathlib import Path


def register(subparsers) -> None:
    p = subparsers.add_parser("calibrate", help="thresholds from fault-free bags for a false-alarm rate",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", required=True, type=Path, help="multi-model YAML (from identify bag)")
    p.add_argument("--gains", required=True, type=Path, help="gains YAML (from design pi)")
    p.add_argument("--bags", required=True, nargs="+", help="fault-free bags")
    p.add_argument("--far", required=True, type=float, help="target false-alarm rate, alarms per hour")
    p.add_argument("--out", required=True, type=Path, help="monitor file to write")
    p.add_argument("--report", type=Path, default=None, help="JSON report (default: OUT with .json)")
    p.add_argument("--tau", type=float, default=0.1, help="low pass of the fault signal, s (0.1)")
    p.add_argument("--skip", type=float, default=1.0, help="warm-up excluded at the start of each bag, s (1)")
    p.add_argument("--block", type=float, default=10.0, help="block length of the tail fit, s (10)")
    p.add_argument("--threshold", choices=("fixed", "activity"), default="fixed",
                   help="fixed thresholds, or thresholds rising with input activity (default fixed)")
    p.add_argument("--activity-inputs", nargs="+", default=None, metavar="INPUT",
                   help="activity: input names or indices whose rate of change is the activity (default: all)")
    p.add_argument("--activity-smooth", type=float, default=None, metavar="S",
                   help="activity: smoother on the inputs before differencing, s (default 5 sample periods)")
    p.add_argument("--decay-grid", type=float, nargs="+", default=None, metavar="S",
                   help="activity: envelope decays tried per channel, s (default 0.05 0.1 0.2 0.4 0.8 1.6)")
    p.set_defaults(func=_run)


def _run(a) -> int:
    import sys

    from fdi_monitor.plaindata import write_yaml
    from fdi_monitor.workflow.calibrate import DECAY_GRID_S, ActivitySettings, calibrate_from_bags
    from fdi_monitor.workflow.identify import WorkflowError, write_report

    try:
        activity = None
        if a.threshold == "activity":
            activity = ActivitySettings(inputs=_input_indices(a.model, a.activity_inputs), smooth_tau=a.activity_smooth,
                                        decay_grid=tuple(a.decay_grid or DECAY_GRID_S))
        out = calibrate_from_bags(a.model, a.gains, a.bags, a.far, a.out, tau=a.tau, skip_s=a.skip,
                                  block_s=a.block, threshold=a.threshold, activity=activity,
                                  progress=lambda m: print(f"  {m}", file=sys.stderr))
    except (WorkflowError, ValueError, OSError) as exc:
        print(f"fdi-monitor calibrate: {exc}", file=sys.stderr)
        return 2
    a.out.parent.mkdir(parents=True, exist_ok=True)
    write_yaml(a.out, out.document, f"Monitor calibrated by fdi-monitor calibrate for {a.far:g} alarms/hour "
                                    f"on {len(a.bags)} fault-free bag(s)")
    report_path = a.report or a.out.with_suffix(".json")
    write_report(out.report, report_path)
    ach = out.report["cross_validation"]["achieved"]
    g4 = lambda v: [float(f"{x:.4g}") for x in v]  # noqa: E731
    if out.adaptive is None:
        print(f"monitor: {a.out}; thresholds {g4(out.thresholds)}")
    else:
        print(f"monitor: {a.out}; activity thresholds base {g4(out.thresholds)} + gain {g4(out.adaptive['gain'])} "
              f"× activity (decay {g4(out.adaptive['decay_tau'])} s)")
    if "rate_per_hour" in ach:
        lo, hi = ach["ci95_per_hour"]
        print(f"  held-out (leave one bag out): {ach['alarms']} alarm(s) in {ach['hours']:.3g} h = "
              f"{ach['rate_per_hour']:.3g}/h, 95 % interval [{lo:.3g}, {hi:.3g}]/h (target {a.far:g}/h)")
    else:
        print(f"  {ach['note']}")
    print(f"report: {report_path}")
    return 0


def _input_indices(model_path, given) -> tuple[int, ...]:
    """``--activity-inputs`` (names or indices) as indices of the model's inputs (default all)."""
    from fdi_monitor.multimodel import DecoupledMultiModel
    from fdi_monitor.workflow.identify import WorkflowError

    names = list(DecoupledMultiModel.load(model_path).input_names)
    if not given:
        return tuple(range(len(names)))
    out = []
    for g in given:
        if g in names:
            out.append(names.index(g))
        elif g.isdigit() and int(g) < len(names):
            out.append(int(g))
        else:
            raise WorkflowError(f"--activity-inputs: {g!r} is not an input of the model (inputs: {', '.join(names)}; "
                                "or an index)")
    return tuple(out)
