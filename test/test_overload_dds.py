"""Overload: a real Cyclone DDS publisher outpaces the DFIM observer (its own OS process).

Fault-free DFIM simulator data is published on the observer's two input topics (reliable
keep-all) several times faster than the observer can monitor it, for a few seconds.  The
observer's input-lag guard (``max_input_lag_s``, docs/reliability.md, overload) must then

* report WARN ``overload: input N s behind, K samples dropped`` on ``/diagnostics``, with a
  positive ``overload_dropped`` counter in its statuses;
* stay close to the present: no output describes a pair sent much longer ago than the
  lag bound (without the guard the backlog sits in the reader and the lag grows with
  every second of overload);
* raise no ERROR on the fault-free data (the gaps the drop leaves go through the gap /
  re-initialisation and hold-off rules), and live.

The observer is not slowed by any test hook: the publisher simply sends more pairs per
second than a Python observer monitors.
"""
from __future__ import annotations

import os
import struct
import sys
import time

import numpy as np

from _processes import Proc

from fdi_monitor import runtime
from fdi_monitor.pipeline import status as dg

SEED = 67                  # DFIM simulator seed: fault-free data, never used to tune
PAIRS_PER_S = 6000.0       # several times what the observer monitors per second
SEND_S = 8.0
MAX_LAG_S = 0.5            # the observer's max_input_lag_s in this test
LAG_BOUND_S = 4.0          # generous: the guard keeps the lag near MAX_LAG_S; without it
                           # the backlog of SEND_S seconds makes it grow to tens of seconds
TICK_S = 0.01
TOPICS = ("/dfim/measurement", "/dfim/input")


def _template(msgs, n_values):
    m = msgs.geometry_msgs.Vector3Stamped()
    m.header.frame_id = "dfim"
    return bytearray(m.serialize(use_version_2=False)), n_values


def _encode(buf: bytearray, t_ns: int, values) -> bytes:
    # XCDR1 Vector3Stamped: stamp (int32 sec, uint32 nanosec) after the 4-byte
    # encapsulation header, the three doubles of the vector at the end
    struct.pack_into("<iI", buf, 4, *divmod(int(t_ns), 1_000_000_000))
    vec = [float(v) for v in values] + [0.0] * (3 - len(values))
    struct.pack_into("<3d", buf, len(buf) - 24, *vec)
    return bytes(buf)


def test_overload_drops_with_warn_and_bounded_lag(dds_backend):
    from dfim_fdi.registration import DfimAdapter

    n = int(PAIRS_PER_S * SEND_S)
    block = DfimAdapter(SEED, "monitoring", {}, None).next_block(n + 1000)
    t_ns = np.round(block["t"] * 1e9).astype(np.int64)
    U, Y = block["u"], block["y"]

    obs = Proc([sys.executable, "-m", "fdi_monitor.nodes.entry", "dfim_observer", "--ros-args",
                "-p", "stale_timeout_s:=5.0", "-p", f"max_input_lag_s:={MAX_LAG_S}"],
               env=dict(os.environ, PYTHONUNBUFFERED="1", FDI_MONITOR_BACKEND="dds"))
    try:
        runtime.init([])
        msgs = runtime.messages()
        node = runtime.create_node("overload_publisher")
        V = msgs.geometry_msgs.Vector3Stamped
        q = runtime.qos.RELIABLE_KEEP_ALL
        pubs = [node.create_publisher(V, t, q) for t in TOPICS]
        diags: list = []
        node.create_subscription(msgs.diagnostic_msgs.DiagnosticArray, "/diagnostics",
                                 lambda m: diags.append(dg.from_msg(m)[1]), q)
        sent_at: dict[int, float] = {}
        lags: list[float] = []

        def on_estimate(data):
            sec, nsec = struct.unpack_from("<iI", bytes(data[:12]), 4)
            t_sent = sent_at.get(sec * 1_000_000_000 + nsec)
            if t_sent is not None:
                lags.append(time.monotonic() - t_sent)
        node.create_subscription(V, "/dfim/observer/fault_estimate", on_estimate, q, raw=True)
        assert runtime.spin_until(lambda: all(p.get_subscription_count() > 0 for p in pubs),
                                  [node], timeout_sec=60.0), obs.output
        runtime.spin_until(lambda: False, [node], timeout_sec=1.0)

        # a clean lead-in at a rate the observer follows, so that it starts settled
        bufs = [_template(msgs, 3)[0], _template(msgs, 1)[0]]
        lead = 1000
        for k in range(lead):
            pubs[0].publish(_encode(bufs[0], t_ns[k], Y[k]))
            pubs[1].publish(_encode(bufs[1], t_ns[k], U[k, :1]))
            if k % 50 == 49:
                runtime.spin_until(lambda: False, [node], timeout_sec=0.05)
        runtime.spin_until(lambda: False, [node], timeout_sec=1.0)
        n_lead_diags = len(diags)

        # the overload: PAIRS_PER_S pairs per second, paced in ticks
        t0 = time.monotonic()
        sent = 0
        while sent < n:
            owed = min(int(PAIRS_PER_S * (time.monotonic() - t0)), n) - sent
            for _ in range(max(owed, 0)):
                k = lead + sent
                sent_at[int(t_ns[k])] = time.monotonic()
                pubs[0].publish(_encode(bufs[0], t_ns[k], Y[k]))
                pubs[1].publish(_encode(bufs[1], t_ns[k], U[k, :1]))
                sent += 1
            runtime.spin_until(lambda: False, [node], timeout_sec=TICK_S)
        send_s = time.monotonic() - t0
        # let what the observer still holds come out (the dropped pairs never do)
        seen = [len(lags), time.monotonic()]

        def settled():
            if len(lags) != seen[0]:
                seen[:] = [len(lags), time.monotonic()]
            return time.monotonic() - seen[1] > 2.0
        runtime.spin_until(settled, [node], timeout_sec=60.0)
        assert obs.running(), obs.output
    finally:
        runtime.shutdown()
        obs.interrupt()

    records = [r for batch in diags for r in batch]
    assert records, "no /diagnostics"
    overload = [r for r in records if r.level == dg.WARN and r.message.startswith("overload: input")]
    assert overload, (f"no WARN overload in {len(records)} statuses, publisher at {sent / send_s:.0f} pairs/s "
                      f"(messages: {sorted({r.message for r in records})[:8]})\n{obs.output[-3000:]}")
    without = [r.message[:40] for r in records if r.value(dg.OVERLOAD_DROPPED_KEY) is None]
    assert not without, f"{len(without)} statuses without {dg.OVERLOAD_DROPPED_KEY}: {without[:3]}"
    dropped = max(int(r.value(dg.OVERLOAD_DROPPED_KEY)) for r in records)
    assert dropped > 0
    assert "samples dropped" in overload[-1].message
    errors = [r for r in records if r.level == dg.ERROR]
    assert not errors, f"{len(errors)} ERROR statuses on fault-free data, e.g. {errors[0].name}: {errors[0].message}"
    assert lags, "no output during the overload"
    assert max(lags) < LAG_BOUND_S, f"outputs up to {max(lags):.1f} s behind the publisher"
    # the lead-in was monitored without any drop
    lead_dropped = [int(r.value(dg.OVERLOAD_DROPPED_KEY) or 0) for batch in diags[:n_lead_diags] for r in batch]
    assert not any(lead_dropped), "input dropped at a rate the observer follows"


def test_overload_state_makes_every_status_warn_with_the_counter():
    """The pipeline side: while a live node reports overload, every channel's status is at
    least WARN with the overload text first and the ``overload_dropped`` count; a replay
    (no live node) carries no such value."""
    from fdi_monitor.pipeline import ObserverApp, ObserverConfig, preset_parameters

    app = ObserverApp(ObserverConfig.from_params(preset_parameters("dfim")), node_name="dfim_observer")
    core = app.core
    assert all(r.value(dg.OVERLOAD_DROPPED_KEY) is None for r in core.compose(0))
    core.overload_dropped = 0
    assert [r.value(dg.OVERLOAD_DROPPED_KEY) for r in core.compose(0)] == ["0"] * len(app.channels)
    core.overload_dropped = 42
    core.overload_message = "overload: input 1.2 s behind, 42 samples dropped"
    recs = core.compose(0)
    assert all(r.level >= dg.WARN and r.message.startswith(core.overload_message) for r in recs)
    assert [r.value(dg.OVERLOAD_DROPPED_KEY) for r in recs] == ["42"] * len(app.channels)
    core.overload_message = None
    assert not any(r.message.startswith("overload") for r in core.compose(0))
