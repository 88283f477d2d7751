"""Offline replay throughput on a demo-size DFIM bag: raw MCAP reading against the replay end to
end (bag → decoded columns → batch monitor → results), and the split by stage.

    nice python bench/bench_replay.py [--duration 60] [--bag RECORDED_BAG] [--no-write]

Without ``--bag`` the bag is made by the DFIM simulator's plant adapter with the demo's fault
scenario, its messages (input, measurement, true output, true fault) built and serialised by the
DDS backend's message classes as the simulator node publishes them, logged in that order.  ``--bag`` takes a recorded bag instead (e.g. ``recorded_bag/`` of ``fdi-monitor
demo dfim``).  Prints samples/s of the replay to its results and with its output bag written, the
time of reading the same bag's input messages with the ``mcap`` reader alone (no decoding; one
sample = one input + one measurement message) and the ratio of the two, measured in one run.
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path


def make_bag(path: Path, duration: float) -> int:
    """A fault-scenario DFIM input bag of ``duration`` s; returns the number of samples."""
    from fdi_monitor.bag import BagWriter
    from fdi_monitor.commands.demo import fault_spec
    from fdi_monitor.pipeline import preset_parameters as observer_preset
    from fdi_monitor.pipeline.mapping import set_path
    from fdi_monitor.pipeline.simulation import make_plant, preset_parameters
    from fdi_monitor.runtime import dds_msgs

    params = preset_parameters("dfim")
    params.update(duration_s=duration, faults=fault_spec("dfim", duration))
    spec, plant = make_plant(params)
    obs = observer_preset("dfim")
    ts_ns = int(round(plant.sample_time * 1e9))
    total = int(round(duration / plant.sample_time))
    w = BagWriter(path)
    topics = {"u": (obs["input_topic"], spec.input), "y": (obs["measurement_topic"], spec.measurement)}
    classes = {k: dds_msgs.get_message_class(lay.type) for k, (_, lay) in topics.items()}
    ch = {k: w.add_topic(topic, classes[k]) for k, (topic, _) in topics.items()}
    vec = dds_msgs.get_message_class("geometry_msgs/msg/Vector3Stamped")
    truth = {"y_true": w.add_topic(params["truth_output_topic"], vec),
             "faults": w.add_topic(params["truth_fault_topic"], vec)}
    k = 0
    while k < total:
        block = plant.next_block(min(1000, total - k))
        for i in range(block["t"].shape[0]):
            t_ns = (k + i) * ts_ns
            for j, key in enumerate(("u", "y")):       # the simulator node's order
                _, lay = topics[key]
                m = classes[key]()
                m.header.stamp.sec, m.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
                for p, v in lay.constants.items():
                    set_path(m, p, float(v))
                for p, v in zip(lay.fields, block[key][i]):
                    set_path(m, p, float(v))
                w.write(ch[key], 1_000_000_000 + t_ns + 1000 * j, m.serialize())
            for j, key in enumerate(("y_true", "faults")):   # and the truth, as it publishes
                m = vec()
                m.header.stamp.sec, m.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
                m.vector.x, m.vector.y, m.vector.z = (list(block[key][i]) + [0.0] * 3)[:3]
                w.write(truth[key], 1_000_000_000 + t_ns + 2000 + 1000 * j, m.serialize())
        k += block["t"].shape[0]
    w.close()
    return total


def raw_read(bag: Path, topics: list[str]) -> int:
    """Iterate the raw messages of ``topics`` with the ``mcap`` reader alone (no decoding)."""
    from mcap.reader import make_reader

    n = 0
    for mcap in sorted(bag.glob("*.mcap")) if bag.is_dir() else [bag]:
        with open(mcap, "rb") as fh:
            n += sum(1 for _ in make_reader(fh).iter_messages(topics=topics))
    return n


def best_of(repeat: int, fn):
    """``(seconds, result)`` of the fastest of ``repeat`` calls, in CPU time of this process
    (the machine may be shared: CPU time is what one core spends, whatever else runs)."""
    best, out = float("inf"), None
    for _ in range(repeat):
        t = time.process_time()
        out = fn()
        best = min(best, time.process_time() - t)
    return best, out


def _stages(bag: Path) -> dict[str, float]:
    """CPU seconds of each stage of one replay, through the replay's own functions."""
    from fdi_monitor.pipeline import ObserverApp, ObserverConfig
    from fdi_monitor.replay import _collect, observer_params, read_inputs, write_output_bag

    out: dict[str, float] = {}
    t = time.process_time()
    app = ObserverApp(ObserverConfig.from_params(observer_params("dfim")), node_name="dfim_observer")
    out["setup"] = time.process_time() - t
    t = time.process_time()
    inputs = read_inputs(app, bag)
    out["read"] = time.process_time() - t
    t = time.process_time()
    run = app.core.process_columns(inputs.t_ns, inputs.U, inputs.Y, inputs.problems, has_stamp=inputs.has_stamp)
    out["monitor"] = time.process_time() - t
    t = time.process_time()
    res = _collect(app, run)
    out["collect"] = time.process_time() - t
    with tempfile.TemporaryDirectory() as d:
        t = time.process_time()
        write_output_bag(Path(d) / "out", app, res, run)
        out["write"] = time.process_time() - t
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=60.0, help="bag length, s (1 kHz; the demo's 60 000 samples)")
    ap.add_argument("--bag", default=None, help="replay this recorded bag instead of making one")
    ap.add_argument("--no-write", action="store_true", help="skip the run that writes the output bag")
    ap.add_argument("--repeat", type=int, default=3, help="best of this many runs per measurement")
    a = ap.parse_args()
    from fdi_monitor.pipeline import preset_parameters
    from fdi_monitor.replay import replay_bag

    obs = preset_parameters("dfim")
    topics = [obs["input_topic"], obs["measurement_topic"]]
    with tempfile.TemporaryDirectory() as d:
        if a.bag:
            bag = Path(a.bag)
        else:
            bag = Path(d) / "in"
            t = time.perf_counter()
            make_bag(bag, a.duration)
            print(f"made {bag} in {time.perf_counter() - t:.1f} s")
        # warm up: imports, the monitor's compiled kernels, the codecs (one-off costs)
        replay_bag(bag, None, preset="dfim")
        t_raw, n_raw = best_of(a.repeat, lambda: raw_read(bag, topics))
        t_res, res = best_of(a.repeat, lambda: replay_bag(bag, None, preset="dfim"))
        stages = {}
        for _ in range(a.repeat):
            for key, v in _stages(bag).items():
                stages[key] = min(stages.get(key, v), v)
        K = int(res.counts["received"])
        print(f"bag: {K} samples ({n_raw} input+measurement messages), {res.t_ns.size} accepted, "
              f"{len(res.diagnostics)} statuses; CPU seconds, best of {a.repeat}")
        print(f"  mcap reader alone       {t_raw:7.3f} s  {K / t_raw:10.0f} samples/s")
        print(f"  replay to results       {t_res:7.3f} s  {K / t_res:10.0f} samples/s  "
              f"(x{t_res / t_raw:.2f} the raw read)")
        for key, label in (("setup", "setup (monitor file)"), ("read", "read (bag → samples)"),
                           ("monitor", "monitor (batch)"), ("collect", "collect (columns)")):
            print(f"    {label:22s}{stages[key]:7.3f} s  {K / stages[key]:10.0f} samples/s")
        if not a.no_write:
            out = Path(d) / "out"

            def with_bag():
                import shutil

                shutil.rmtree(out, ignore_errors=True)
                return replay_bag(bag, out, preset="dfim")
            t_all, res = best_of(a.repeat, with_bag)
            w = stages["write"]
            n_out = 4 * res.t_ns.size + len(res.diagnostics)
            print(f"  replay with output bag  {t_all:7.3f} s  {K / t_all:10.0f} samples/s  "
                  f"(x{t_all / t_raw:.2f} the raw read)")
            print(f"    write ({n_out} msgs)  {w:7.3f} s  {n_out / w:10.0f} messages/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
