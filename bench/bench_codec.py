"""What the backend's message codec alone costs the observer per sample, and the rate it caps.

The observer decodes two messages per sample (input and measurement) and encodes four
``Vector3Stamped`` outputs, plus a ``DiagnosticArray`` at ``diagnostics_period_s`` (and on
every change).  With one codec per backend — the backend's own message classes — that work
is done per message in Python on the Cyclone DDS backend (cyclonedds' IDL machinery) and
through rclpy's Python ↔ C message conversion on rclpy.  This benchmark times exactly that
work, on messages of the sizes the DFIM observer publishes, and prints the input rate that
the codec alone would allow with no middleware and no monitoring at all::

    ceiling (samples/s) = 1 / (2 · decode(Vector3Stamped) + 4 · encode(Vector3Stamped))

(a ``DiagnosticArray`` per sample adds ``encode(DiagnosticArray)``).  For comparison it times
the same messages with ``rosbags``' CDR codec (``Typestore.serialize_cdr`` /
``deserialize_cdr``), a library codec the Cyclone backend could use instead.

Run, on each backend::

    FDI_MONITOR_BACKEND=dds   .venv/bin/python bench/bench_codec.py
    FDI_MONITOR_BACKEND=rclpy .venv-ros/bin/python bench/bench_codec.py

Nothing is asserted; the figures go to docs/benchmarks.md with this command.
"""
from __future__ import annotations

import argparse
import time

import numpy as np


def per_call_us(fn, repeat: int) -> float:
    """Median over 5 rounds of the mean time of one call (µs)."""
    rounds = []
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(repeat):
            fn()
        rounds.append((time.perf_counter() - t0) / repeat * 1e6)
    return float(np.median(rounds))


def observer_statuses():
    """The DFIM observer's statuses after 200 fault-free-looking samples (their real size)."""
    from fdi_monitor.pipeline import ObserverApp, ObserverConfig, preset_parameters

    app = ObserverApp(ObserverConfig.from_params(preset_parameters("dfim")), node_name="dfim_observer")
    core = app.core
    rng = np.random.default_rng(0)
    for k in range(200):
        core.offer(1_000_000_000 + k * 1_000_000, rng.normal(size=len(app.u_map)) * 0.01,
                   rng.normal(size=len(app.y_map)) * 0.01)
    return core.compose(1_200_000_000)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=2000, help="calls per round (Vector3Stamped)")
    a = ap.parse_args()

    from fdi_monitor import runtime
    from fdi_monitor.pipeline.status import to_msg

    runtime.init([])
    try:
        msgs = runtime.messages()
        vec_cls = msgs.geometry_msgs.Vector3Stamped
        vec = vec_cls()
        vec.header.stamp.sec, vec.header.stamp.nanosec, vec.header.frame_id = 1, 2, "dfim"
        vec.vector.x, vec.vector.y, vec.vector.z = 0.1, -0.2, 0.3
        vec_bytes = runtime.serialize_message(vec)
        diag = to_msg(observer_statuses(), 1_200_000_000, msgs)
        diag_bytes = runtime.serialize_message(diag)
        n_values = sum(len(s.values) for s in diag.status)

        t_enc = per_call_us(lambda: runtime.serialize_message(vec), a.repeat)
        t_dec = per_call_us(lambda: runtime.deserialize_message(vec_bytes, vec_cls), a.repeat)
        t_diag = per_call_us(lambda: runtime.serialize_message(diag), max(a.repeat // 10, 50))

        from rosbags.typesys import Stores, get_typestore

        store = get_typestore(Stores.ROS2_JAZZY)
        rb_vec = store.deserialize_cdr(vec_bytes, "geometry_msgs/msg/Vector3Stamped")
        rb_diag = store.deserialize_cdr(diag_bytes, "diagnostic_msgs/msg/DiagnosticArray")
        r_enc = per_call_us(lambda: store.serialize_cdr(rb_vec, "geometry_msgs/msg/Vector3Stamped"), a.repeat)
        r_dec = per_call_us(lambda: store.deserialize_cdr(vec_bytes, "geometry_msgs/msg/Vector3Stamped"), a.repeat)
        r_diag = per_call_us(lambda: store.serialize_cdr(rb_diag, "diagnostic_msgs/msg/DiagnosticArray"),
                             max(a.repeat // 10, 50))
    finally:
        runtime.shutdown()

    print(runtime.describe_backend())
    print(f"messages: Vector3Stamped {len(vec_bytes)} B; DiagnosticArray {len(diag_bytes)} B "
          f"({len(diag.status)} statuses, {n_values} key/values)")
    print(f"{'per message (us)':<34} {'backend classes':>16} {'rosbags codec':>14} {'ratio':>7}")
    for name, ours, theirs in (("encode Vector3Stamped", t_enc, r_enc), ("decode Vector3Stamped", t_dec, r_dec),
                               ("encode DiagnosticArray", t_diag, r_diag)):
        print(f"{name:<34} {ours:>16.1f} {theirs:>14.1f} {ours / theirs:>6.2f}x")
    per_sample = 2 * t_dec + 4 * t_enc
    per_sample_rb = 2 * r_dec + 4 * r_enc
    print(f"codec per sample, 2 decodes + 4 encodes: {per_sample:.0f} us (rosbags {per_sample_rb:.0f} us)")
    print(f"  ceiling from the codec alone: {1e6 / per_sample:,.0f} samples/s = {2e6 / per_sample:,.0f} input msg/s "
          f"(rosbags {1e6 / per_sample_rb:,.0f} samples/s); with a DiagnosticArray per sample "
          f"{1e6 / (per_sample + t_diag):,.0f} samples/s")
    print(f"  share of a 1 kHz sample period spent in the codec: {per_sample / 1000:.0%} "
          f"(+{t_diag / 1000:.0%} with a status per sample)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
