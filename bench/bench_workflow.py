"""Offline workflow throughput on induction-motor bags, one core: each stage of the bag workflow
(``identify bag``, ``calibrate`` fixed and activity, ``validate``, ``replay``) from the bags to
its results, as samples/s and as a ratio to reading the same bags' raw messages with the
``mcap`` reader alone, against the target of 100 000 samples/s per stage.

    nice python bench/bench_workflow.py                       # bags recorded through the nodes
    nice python bench/bench_workflow.py --synthetic --duration 1800   # longer bags, written directly

Bags.  By default every bag is recorded **through the nodes** (``dfim_fdi.im_bags.record_bags``:
the generic simulator streaming plant ``im`` and the recorder, two OS processes over DDS on
loopback; ``ROS_DOMAIN_ID`` from the environment), as ``python -m dfim_fdi.im_proof`` does.
``--synthetic`` writes the same topics, types and stamps straight from the plant adapter
(``dfim_fdi.registration.ImAdapter``) with the bag layer's column encoder: the same samples as
a complete node recording of the same seed, minutes of data in seconds, for the long-duration
figures.  ``--bags DIR`` reuses the bags of an earlier run (``DIR/<role>_<seed>``).

Roles (seeds as in ``dfim_fdi.im_proof``): identification 1 (+2 with ``--bags-per-role 2``),
validation 3, calibration 101…, held-out 201….  One sample = one input and one measurement
message (500 samples/s of bag time).

Stages, each through the workflow's public functions, the monitor built as the commands build
it, timed in CPU seconds of this process (``time.process_time``; the machine may be shared),
best of ``--repeat`` runs (the first run also pays the compiled-kernel cache and imports):

* ``identify``: ``identify_from_bags`` (read, split, clustering with the radius tuned to
  ``--clusters`` centres, order tests, least squares, global model, NRMSE); samples = the
  identification and validation bags'.
* ``calibrate fixed`` / ``calibrate activity``: ``calibrate_from_bags`` with leave-one-bag-out
  cross-validation; samples = the calibration bags'.
* ``validate``: ``validate_from_bags`` without the minimal-detectable search: one scoring pass
  per held-out bag with every injection added together (read, inject, batch monitor, score);
  samples = the held-out bags'.  The minimal-detectable-step search (a doubling/halving bracket,
  then bisection, each trial a 20 s segment of every bag) is timed separately: its trials and
  monitored samples per second, and its total time.
* ``replay``: ``fdi_monitor.replay.replay_bag`` (the observer pipeline, no output bag) on each
  held-out bag; samples = the held-out bags'.

``--profile DIR`` writes a cProfile file per stage (its last run).
"""
from __future__ import annotations

import os

# one core: single-threaded BLAS and numba before numpy is imported anywhere
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import math  # noqa: E402
import cProfile  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

TARGET = 100_000.0          # samples/s per stage
TOPICS = ["/im/input", "/im/measurement"]
INJECTIONS = ("i_s:step:0.55:14:21", "speed:step:6.28:109:130")   # paper [DFIM] section 6 scenario


def pin_one_core() -> str:
    """Run this process on one CPU (``taskset -c`` equivalent) where the OS allows it."""
    if not hasattr(os, "sched_setaffinity"):
        return "affinity not supported: all cores"
    cpus = sorted(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {cpus[0]})
    return f"pinned to CPU {cpus[0]} (of {len(cpus)})"


def write_synthetic_bag(path: Path, seed: int, duration: float) -> int:
    """The IM bench's input and measurement topics of ``duration`` s straight from the plant
    adapter (stamps ``k·T_s``, log times as the nodes' order: input, then measurement)."""
    import numpy as np

    from dfim_fdi.im_bags import INPUT_TOPIC, MEASUREMENT_TOPIC
    from dfim_fdi.registration import ImAdapter
    from fdi_monitor.bag import BagWriter, encode_columns

    typ = "geometry_msgs/msg/Vector3Stamped"
    plant = ImAdapter(seed)
    total = int(round(duration / plant.sample_time))
    ts_ns = int(round(plant.sample_time * 1e9))
    w = BagWriter(path)
    ch_u, ch_y = w.add_topic(INPUT_TOPIC, typ), w.add_topic(MEASUREMENT_TOPIC, typ)
    k = 0
    while k < total:
        n = min(20_000, total - k)
        b = plant.next_block(n)
        stamp = (k + np.arange(n, dtype=np.int64)) * ts_ns
        msg_u = encode_columns(typ, "im", stamp, b["u"], ("vector.x", "vector.y"))
        msg_y = encode_columns(typ, "im", stamp, b["y"], ("vector.x", "vector.y"))
        for i, s in enumerate(stamp.tolist()):
            w.write(ch_u, 1_000_000_000 + s, msg_u[i])
            w.write(ch_y, 1_000_000_000 + s + 1000, msg_y[i])
        k += n
    w.close()
    return total


def make_bags(directory: Path, roles: dict[str, list[int]], duration: float, synthetic: bool) -> dict[str, list[str]]:
    """``{role: [bag paths]}``; bags already in ``directory`` are kept."""
    out: dict[str, list[str]] = {}
    for role, seeds in roles.items():
        paths = []
        for s in seeds:
            p = directory / f"{role}_{s}"
            if not p.exists():
                t = time.perf_counter()
                if synthetic:
                    write_synthetic_bag(p, s, duration)
                else:
                    from dfim_fdi.im_bags import record_bags

                    record_bags(directory, [s], duration, prefix=role)
                print(f"  {'wrote' if synthetic else 'recorded'} {p.name} ({duration:g} s) in "
                      f"{time.perf_counter() - t:.1f} s", flush=True)
            paths.append(str(p))
        out[role] = paths
    return out


def raw_read(bags: list[str]) -> int:
    """Iterate the input and measurement messages with the ``mcap`` reader alone (no decoding)."""
    from mcap.reader import make_reader

    n = 0
    for bag in bags:
        for f in sorted(Path(bag).glob("*.mcap")):
            with open(f, "rb") as fh:
                n += sum(1 for _ in make_reader(fh).iter_messages(topics=TOPICS))
    return n


def timed(repeat: int, fn, profile: Path | None = None):
    """``(best CPU s, best wall s, result)`` over ``repeat`` calls; the last one profiled."""
    best_cpu = best_wall = float("inf")
    out = None
    for i in range(repeat):
        prof = cProfile.Profile() if (profile is not None and i == repeat - 1) else None
        c, w = time.process_time(), time.perf_counter()
        if prof:
            prof.enable()
        out = fn()
        if prof:
            prof.disable()
        c, w = time.process_time() - c, time.perf_counter() - w
        if prof:
            prof.dump_stats(str(profile))
        best_cpu, best_wall = min(best_cpu, c), min(best_wall, w)
    return best_cpu, best_wall, out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=60.0, help="length of every bag, s (500 samples/s; 60)")
    ap.add_argument("--synthetic", action="store_true", help="write the bags from the plant adapter instead "
                    "of recording them through the nodes")
    ap.add_argument("--bags", type=Path, default=None, help="directory of the bags (kept; default: temporary)")
    ap.add_argument("--bags-per-role", type=int, default=2, help="identification, calibration and held-out "
                    "bags each (2; validation: 1)")
    ap.add_argument("--clusters", type=int, default=8, help="identify: radius tuned to this many clusters (8)")
    ap.add_argument("--repeat", type=int, default=2, help="best of this many runs per stage (2)")
    ap.add_argument("--no-mdf", action="store_true", help="skip timing the minimal-detectable-step search")
    ap.add_argument("--profile", type=Path, default=None, help="directory for one cProfile file per stage")
    ap.add_argument("--identify-only", action="store_true", help="time the identification alone")
    a = ap.parse_args()
    from _machine import idle_summary

    print(f"machine: {idle_summary()}; threads 1 (BLAS, numba)")
    n = max(1, a.bags_per_role)
    roles = {"ident": [1 + i for i in range(n)], "valid": [n + 1], "calib": [101 + i for i in range(n)],
             "heldout": [201 + i for i in range(n)]}
    with tempfile.TemporaryDirectory() as tmp:
        bag_dir = a.bags or Path(tmp) / "bags"
        bag_dir.mkdir(parents=True, exist_ok=True)
        work = Path(tmp)
        if a.profile:
            a.profile.mkdir(parents=True, exist_ok=True)
        prof = (lambda name: a.profile / f"{name}.prof") if a.profile else (lambda name: None)
        print(f"bags in {bag_dir} ({'synthetic' if a.synthetic else 'recorded through the nodes'}, "
              f"{a.duration:g} s each)", flush=True)
        bags = make_bags(bag_dir, roles, a.duration, a.synthetic)
        print(f"stages {pin_one_core()} (after the recording: the nodes have their own processes)", flush=True)
        rows = run_stages(a, bags, work, prof)
    print_rows(rows)
    return 0


def run_stages(a, bags: dict[str, list[str]], work: Path, prof) -> list[tuple]:
    from dfim_fdi.im_bags import INPUTS, OUTPUTS
    from fdi_monitor.cli import main as cli
    from fdi_monitor.identification import IdentificationOptions
    from fdi_monitor.plaindata import write_yaml
    from fdi_monitor.replay import replay_bag
    from fdi_monitor.workflow.calibrate import calibrate_from_bags
    from fdi_monitor.workflow.identify import identify_from_bags
    from fdi_monitor.workflow.records import read_record, signals_from_spec
    from fdi_monitor.workflow.validate import minimal_detectable, parse_injection, validate_from_bags

    inputs = signals_from_spec(INPUTS, ["f"], ["Hz"])
    outputs = signals_from_spec(OUTPUTS, ["speed", "i_s"], ["rad/s", "A"])
    rows = []

    def raw(bag_list):
        t, _, n_msg = timed(a.repeat, lambda: raw_read(bag_list))
        return t, n_msg // 2

    def row(name, cpu, wall, samples, t_raw, note=""):
        rows.append((name, cpu, wall, samples, t_raw, note))
        print(f"  {name:20s} {cpu:8.2f} s CPU ({wall:.2f} s wall)  {samples / cpu:10.0f} samples/s  "
              f"x{cpu / t_raw:6.1f} the raw read  {note}", flush=True)

    # identify
    id_bags = bags["ident"] + bags["valid"]
    t_raw, K = raw(id_bags)
    row("mcap read (identify)", t_raw, t_raw, K, t_raw)
    opts = IdentificationOptions(coupling="aic", weight_radius=2.0, target_clusters=a.clusters)
    model = work / "model.yaml"

    marks: list[tuple[float, str]] = []

    def identify():
        marks.clear()
        out = identify_from_bags(bags["ident"], inputs, outputs, opts, validation_bags=bags["valid"],
                                 progress=lambda m: marks.append((time.process_time(), m)))
        marks.append((time.process_time(), "end"))
        out.model.save(model)
        return out
    cpu, wall, out = timed(a.repeat, identify, prof("identify"))
    # the radius search costs the same whatever the data's length (a subsample of at most
    # max_points points, one clustering per radius tried): say how much of the stage it is
    t_start = next(t for t, m in marks if m.startswith("identifying"))
    t_clustered = next(t for t, m in marks if m.startswith("clustering:"))
    row("identify", cpu, wall, K, t_raw, f"{out.model.n_models} models; of which radius search "
        f"{t_clustered - t_start:.2f} s ({opts.max_points} points, fixed)")
    if a.identify_only:
        return rows
    gains = work / "gains.yaml"
    c = time.process_time()
    cli(["design", "pi", "--model", str(model), "--out", str(gains)])
    print(f"  (design pi: {time.process_time() - c:.2f} s CPU, not a per-sample stage)")

    # calibrate
    t_raw, K = raw(bags["calib"])
    row("mcap read (calib.)", t_raw, t_raw, K, t_raw)
    monitors = {}
    # the tail fit wants 10 blocks per fold: shorter blocks than the command's 10 s for short bags
    fold_s = (a.duration - 1.0) * (len(bags["calib"]) - 1 or 1)
    block_s = min(10.0, math.floor(fold_s / 10.0 * 10) / 10)
    print(f"  (calibrate: {0.1:g} alarm/h, blocks of {block_s:g} s for the tail fit)")
    for kind in ("fixed", "activity"):
        path = work / f"monitor_{kind}.yaml"

        def calibrate():
            c = calibrate_from_bags(model, gains, bags["calib"], 0.1, path, threshold=kind, block_s=block_s)
            write_yaml(path, c.document)
            return c
        cpu, wall, c = timed(a.repeat, calibrate, prof(f"calibrate_{kind}"))
        monitors[kind] = path
        row(f"calibrate {kind}", cpu, wall, K, t_raw, f"thresholds {[float(f'{h:.4g}') for h in c.thresholds]}")

    # validate and replay on the held-out bags
    t_raw, K = raw(bags["heldout"])
    row("mcap read (held out)", t_raw, t_raw, K, t_raw)
    injections = [parse_injection(s) for s in INJECTIONS]
    bag_s = [float(read_record(b, inputs, outputs).t[-1]) for b in bags["heldout"]]
    injections = [i for i in injections if i.start < min(bag_s)] or [parse_injection("i_s:step:0.55:14:21")]
    cpu, wall, (rep, _, _) = timed(a.repeat, lambda: validate_from_bags(monitors["fixed"], bags["heldout"],
                                                                       injections, mdf=False), prof("validate"))
    s = rep["summary"]
    row("validate (1 pass)", cpu, wall, K, t_raw, f"{len(injections)} injection(s); detected {s['detected']}, "
        f"{s['false_alarms']} false alarm(s)")
    if not a.no_mdf:
        from fdi_monitor.monitor import load_monitor

        mon = load_monitor(monitors["fixed"])
        recs = [read_record(b, inputs, outputs) for b in bags["heldout"]]
        trials = {"runs": 0, "samples": 0}
        orig = mon.run_batch

        def counting(t, u, y, *args, **kw):
            trials["runs"] += 1
            trials["samples"] += len(t)
            return orig(t, u, y, *args, **kw)
        mon.run_batch = counting
        c, w = time.process_time(), time.perf_counter()
        mdf = minimal_detectable(mon, recs, list(mon.channels))
        c, w = time.process_time() - c, time.perf_counter() - w
        mon.run_batch = orig
        steps = {k: (None if v is None else float(f"{v['amplitude']:.4g}")) for k, v in mdf.items()}
        print(f"  {'validate MDF search':20s} {c:8.2f} s CPU ({w:.2f} s wall)  {trials['runs']} segment runs, "
              f"{trials['samples']} monitored samples = {trials['samples'] / c:.0f} samples/s; steps {steps}",
              flush=True)
        rows.append(("validate MDF search", c, w, trials["samples"], None, "monitored segment samples"))
        v = next(r for r in rows if r[0] == "validate (1 pass)")
        # what `fdi-monitor validate` spends by default (its search on): the pass plus the search,
        # per sample of the held-out bags
        row("validate + MDF", v[1] + c, v[2] + w, K, t_raw, "the command's default (search on)")

    def replay():
        return [replay_bag(b, None, preset="im", monitor_file=monitors["fixed"]) for b in bags["heldout"]]
    cpu, wall, res = timed(a.repeat, replay, prof("replay"))
    row("replay", cpu, wall, K, t_raw, f"{sum(r.t_ns.size for r in res)} samples accepted")
    return rows


def print_rows(rows) -> None:
    print(f"\ntarget {TARGET:,.0f} samples/s per stage, one core, CPU time, bag → results:")
    for name, cpu, _wall, samples, t_raw, _note in rows:
        if t_raw is None or name.startswith("mcap"):
            continue
        rate = samples / cpu
        print(f"  {'PASS' if rate >= TARGET else 'FAIL'} {name:20s} {rate:10.0f} samples/s  ({samples} samples, "
              f"x{cpu / t_raw:.1f} the raw mcap read of the same bags)")


if __name__ == "__main__":
    raise SystemExit(main())
