"""The reliability suite: bad input of every kind through a real publisher on the runtime
(Cyclone DDS or rclpy, ``FDI_MONITOR_BACKEND``) into the DFIM observer running as its own
process, on realistic data from the DFIM simulator (docs/reliability.md lists every case).

One observer process serves all cases, in sequence.  Each case is a stretch of one
simulator run: a clean lead-in, the bad input, clean data, then a sensor fault of the
demo's size (10 rpm on speed, 3 A on i_rd, 1 A on i_rq, in turn); the simulator rows
between two cases are not sent, so every case starts with the observer re-initialised
after a gap.  Data are published as fast as the observer takes them (reliable keep-all),
except where a case needs wall time (a silent stream).  Each case asserts that

* the observer process lives;
* ``/diagnostics`` names the case's reason, and is never silent for long;
* no channel is at ERROR on the fault-free data around the bad input (a sensor that
  stays implausible is the exception: it is that sensor's fault, on that channel);
* the fault injected afterwards is detected and isolated within its usual delay: the
  delay the same clean data and fault give through the backend-free pipeline
  (:class:`~fdi_monitor.pipeline.ObserverApp`) on a fresh observer, plus a margin.
"""
from __future__ import annotations

import os
import re
import struct
import subprocess
import sys
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np
import pytest

from _processes import Proc

from fdi_monitor import runtime
from fdi_monitor.pipeline import ObserverApp, ObserverConfig, preset_parameters
from fdi_monitor.pipeline import status as dg

MS = 1_000_000
SEED = 61                      # DFIM simulator seed; never used to choose a parameter
STALE_S = 0.6                  # the observer's stale_timeout_s
PERIOD_S = 0.2                 # its stale_check_period_s (diagnostics timer)
WARN_HOLD_S = 0.2
# rows (1 ms each) around every bad input: the lead-in and the clean stretch outlast the
# hold-off after a re-initialisation or a gap (settle_s, 0.3 s), so that the bad input meets
# a settled monitor and the fault a monitor free to report it; the fault outlasts the
# usual detection delays (0.02-0.12 s) with room to spare
LEAD, CLEAN, FAULT, RECOVER = 320, 350, 200, 300
RESYNC_CLEAN = 800
IN_FLIGHT_NS = 400 * MS        # how far the publisher may run ahead of the observer
CHANNELS = ("speed", "i_rd", "i_rq")
FAULT_SIZE = (10.0, 3.0, 1.0)  # rpm, A, A: the demo's faults (dfim_fdi.registration.fault_spec)
RPM_PER_RAD_S = 60.0 / (2.0 * np.pi)
DELAY_MARGIN_S = 0.05          # over the backend-free delay on the same data
SILENT_MAX_S = 2.5             # longest wall-time gap between two /diagnostics arrivals (the timer
                               # publishes every 0.2 s; the rest is slack for a loaded machine)
FUTURE_2038_NS = 2_147_483_647 * 1_000_000_000
TOPICS = ("/dfim/measurement", "/dfim/input")

# data are published as fast as the observer takes them, so a slow observer (rclpy) is always
# behind its publisher: the input-lag guard (test_overload_dds.py) is off, every sample counts
OBSERVER_ARGS = ["-p", f"stale_timeout_s:={STALE_S}", "-p", f"stale_check_period_s:={PERIOD_S}",
                 "-p", f"warn_hold_s:={WARN_HOLD_S}", "-p", "max_input_lag_s:=0.0"]

WRONG_TYPE_PUBLISHER = """
import sys, threading
from fdi_monitor import runtime
runtime.init([])
node = runtime.create_node("wrong_type_publisher")
msgs = runtime.messages()
lines = []
threading.Thread(target=lambda: lines.extend(sys.stdin), daemon=True).start()
print("ready", flush=True)
runtime.spin_until(lambda: lines, [node], timeout_sec=300)
if lines and lines[0].startswith("stop"):
    runtime.shutdown()
    raise SystemExit(0)
pubs = [node.create_publisher(msgs.sensor_msgs.Imu, "/dfim/measurement", 10),
        node.create_publisher(msgs.geometry_msgs.WrenchStamped, "/dfim/input", 10)]
print("publishing", flush=True)
runtime.spin_until(lambda: len(lines) > 1, [node], timeout_sec=300)
runtime.shutdown()
"""


# ------------------------------------------------------------------ the cases
@dataclass
class Case:
    """One bad-input case: ``body(c)`` sends it through the cursor ``c`` using ``rows``
    simulator rows; ``reason(records)`` is true of a status that reports it."""

    name: str
    rows: int
    body: Callable
    reason: Callable
    lead: int = LEAD
    clean: int = CLEAN
    implausible_channel: int | None = None   # a sensor that stays implausible: its ERROR is right
    backends: tuple = ("dds", "rclpy")
    restart: bool = False                    # clean + fault come from a restarted simulator


def problem(kind, *texts, channels=None):
    """A status reporting input problem ``kind`` (detail containing ``texts``), on ``channels``."""
    def check(r):
        if f"input problem: {kind}" not in r.message:
            return False
        if channels is not None and channel_of(r) not in channels:
            return False
        detail = r.value("last_input_problem") or ""
        return all(t in detail for t in texts)
    return check


def message(*texts, channels=None):
    def check(r):
        return all(t in r.message for t in texts) and (channels is None or channel_of(r) in channels)
    return check


def stale(*texts):
    return lambda r: r.level == dg.STALE and all(t in r.message for t in texts)


def either(*checks):
    return lambda r: any(c(r) for c in checks)


def channel_of(record) -> int:
    return CHANNELS.index(record.name.split(": ")[-1])


def _set(j, value):
    def edit(row):
        row = row.copy()
        row[j] = value
        return row
    return edit


def _value_case(name, stream, j, value, reason):
    def body(c):
        c.send(20)
        if stream == 0:
            c.send(1, y=_set(j, value))
        else:
            c.send(1, u=_set(j, value))
        c.send(79)
    return Case(name, 100, body, reason)


def _cases(limits):
    """Every case; ``limits``: the shipped monitor's plausibility ranges (topic units)."""
    low, high, step_max = limits
    n_silent = int((STALE_S + 0.5) * 1000)
    # first: one stream silent from the observer's start (the measurement flows alone)
    cases = [Case("input silent from the start", n_silent, lambda c: c.paced(n_silent, only=0),
                  stale(f"no input on {TOPICS[1]}"), lead=0)]
    # -- values ------------------------------------------------------------------------
    for name, stream, j, v in (("NaN on speed", 0, 0, np.nan), ("NaN on i_rd", 0, 1, np.nan),
                               ("+Inf on i_rq", 0, 2, np.inf), ("-Inf on speed", 0, 0, -np.inf),
                               ("NaN on the input", 1, 0, np.nan), ("+Inf on the input", 1, 0, np.inf)):
        chans = [j] if stream == 0 else None
        cases.append(_value_case(name, stream, j, v, problem("non_finite", channels=chans)))
    for name, stream, j, v in (("1e20 on speed", 0, 0, 1e20), ("1e100 on i_rd", 0, 1, 1e100),
                               ("1e200 on i_rq", 0, 2, 1e200), ("1e300 on speed", 0, 0, 1e300),
                               ("-1e300 on the input", 1, 0, -1e300), ("1e150 on the input", 1, 0, 1e150)):
        field = f"y[{CHANNELS[j]}]" if stream == 0 else "u["
        cases.append(_value_case(name, stream, j, v, message("implausible sample held", field)))
    cases.append(_value_case("speed 3x beyond its range", 0, 0, 3.0 * high[0],
                             message("implausible sample held", "y[speed]", "outside")))
    cases.append(_value_case("i_rd below its range", 0, 1, 2.0 * low[1],
                             message("implausible sample held", "y[i_rd]", "outside")))

    def spike(c):                      # a jump within the range, beyond the rate bound
        c.send(20)
        c.send(1, y=lambda row: row + np.array([0.0, 0.0, 3.0 * step_max[2]]))
        c.send(79)
    cases.append(Case("rate jump on i_rq", 100, spike, message("implausible sample held", "y[i_rq]", "changed by")))

    def stuck(c):                      # a sensor stuck beyond its range: that sensor's fault
        c.send(20)
        c.send(150, y=_set(1, 2.0 * high[1]))
        c.send(30)
    cases.append(Case("i_rd stuck beyond its range", 200, stuck,
                      message("implausible measurement", channels=[1]), implausible_channel=1))

    def fuzz(c):                       # 200 pairs, every field drawn from absurd values at random
        rng = np.random.default_rng(5)
        nasty = np.array([np.nan, np.inf, -np.inf, 1e300, -1e300, 1e150, 1e20, -1e8])
        c.send(20)
        for _ in range(200):
            def edit(row, rng=rng):
                mask = rng.random(row.shape) < 0.4
                return np.where(mask, rng.choice(nasty, row.shape), row)
            c.send(1, y=edit, u=edit)
        c.send(30)
    # non-finite values are rejected (gaps), finite absurd ones held by the plausibility
    # check; a gap is never interpolated through an absurd value
    cases.append(Case("fuzz: 200 pairs of random absurd values", 250, fuzz,
                      either(problem("non_finite"), message("implausible sample held"))))

    # -- stamps --------------------------------------------------------------------------
    def duplicate(streams):
        def body(c):
            c.send(20)
            c.again(streams)
            c.send(80)
        return body
    cases.append(Case("duplicate pair", 100, duplicate((0, 1)), problem("duplicate")))
    cases.append(Case("duplicate measurement", 100, duplicate((0,)), problem("duplicate", TOPICS[0])))
    cases.append(Case("duplicate input", 100, duplicate((1,)), problem("duplicate", TOPICS[1])))

    def flood(c):
        c.send(20)
        for _ in range(300):
            c.again((0, 1))
        c.send(80)
    cases.append(Case("the same pair 300 times", 100, flood, problem("duplicate")))

    def out_of_order(c):
        c.send(20)
        c.stray(c.t_ns - 10 * MS)
        c.send(80)
    cases.append(Case("pair out of order", 100, out_of_order, problem("out_of_order")))

    def far_future(streams):
        def body(c):
            c.send(20)
            c.stray(FUTURE_2038_NS, streams)
            c.send(80)
        return body
    # the stray message is reported as a time jump, or as unpaired when it reached the
    # pairing alone (which of the two depends on the order the executor delivers the topics)
    future = either(problem("time_jump"), problem("unpaired"))
    cases.append(Case("pair stamped 2038-01-19", 100, far_future((0, 1)), future))
    cases.append(Case("measurement stamped 2038-01-19", 100, far_future((0,)), future))

    def stray_zero(c):
        c.send(20)
        c.stray(0)
        c.send(80)
    cases.append(Case("one pair stamped 0", 100, stray_zero,
                      either(*(problem(k) for k in ("time_jump", "out_of_order", "unpaired")))))

    def rebase(to):
        def body(c):
            c.send(20)
            c.t_ns = to(c)
            c.send(80)
        return body
    resync = problem("resynchronised")
    # the new time base is followed once both topics and then the pairs have moved to it,
    # which takes longer when the executor delivers one topic in runs; the fault comes
    # after the hold-off that follows
    cases.append(Case("publisher restart: stamps back to 0", 100, rebase(lambda c: 0), resync, clean=RESYNC_CLEAN))
    # a step back of 0.34 s, every stamp repeated: when one topic's run reaches the pairing
    # before the other's, the report may be the repeated stamps rather than the new base,
    # and messages of the two passes must not pair where their stamps coincide
    cases.append(Case("bag played in a loop: stamps back to the start", 100, rebase(lambda c: c.t0_ns),
                      either(resync, problem("out_of_order")), clean=RESYNC_CLEAN))

    def skewed_loop(c, ahead=300, before=340, after=80):
        # the same loop with the measurement topic published 300 messages ahead of the input
        # (as a lagging publisher or an executor's runs of one topic deliver them): while the
        # measurement is on its second pass the input is still on its first, with the same
        # stamps; no message of one pass may pair with one of the other
        stamps = [c.t_ns + k * MS for k in range(before)] + [c.t_ns + k * MS for k in range(after)]
        rows = [c.row + k for k in range(before + after)]
        u_msgs = [(1, st, c.U[r]) for st, r in zip(stamps, rows)]
        y_msgs = [(0, st, c.Y[r]) for st, r in zip(stamps, rows)]
        order = y_msgs[:ahead] + [m for pair in zip(u_msgs[:-ahead], y_msgs[ahead:]) for m in pair] \
            + u_msgs[-ahead:]
        for i, (stream, st, values) in enumerate(order):
            c.h.publish(stream, st, values)
            if i % 200 == 199:
                c.h.spin()
        c.row, c.t_ns = rows[-1] + 1, stamps[-1] + MS
        c.last = (stamps[-1], c.U[rows[-1]], c.Y[rows[-1]])
    cases.append(Case("bag played in a loop, the measurement 300 messages ahead", 420, skewed_loop,
                      either(resync, problem("out_of_order")), lead=0, clean=RESYNC_CLEAN))
    cases.append(Case("clock jumps 60 s forward", 100, rebase(lambda c: c.t_ns + 60_000 * MS),
                      problem("resynchronised", "+60."), clean=RESYNC_CLEAN))
    cases.append(Case("clock jumps 3 s forward", 100, rebase(lambda c: c.t_ns + 3_000 * MS),
                      problem("reinitialised", "3000 samples")))
    cases.append(Case("clock jumps 5 s back", 100, rebase(lambda c: c.t_ns - 5_000 * MS), resync, clean=RESYNC_CLEAN))

    # -- pairing -------------------------------------------------------------------------
    def lossy(n, drop_y=None, drop_u=None):
        def body(c):
            c.send(n, drop_y=drop_y, drop_u=drop_u)
        return body
    gap_or_unpaired = either(problem("gap"), problem("unpaired"))
    cases.append(Case("every 2nd pair missing", 400, lossy(400, lambda i: i % 2, lambda i: i % 2), problem("gap")))
    cases.append(Case("every 10th pair missing", 400, lossy(400, lambda i: i % 10 == 9, lambda i: i % 10 == 9),
                      problem("gap")))
    cases.append(Case("every 4th measurement missing", 400, lossy(400, drop_y=lambda i: i % 4 == 3),
                      problem("unpaired")))
    cases.append(Case("every 4th input missing", 400, lossy(400, drop_u=lambda i: i % 4 == 3),
                      problem("unpaired")))
    cases.append(Case("one measurement without its input", 100, lossy(100, drop_u=lambda i: i == 20),
                      gap_or_unpaired))
    cases.append(Case("one input without its measurement", 100, lossy(100, drop_y=lambda i: i == 20),
                      gap_or_unpaired))

    def silent(stream, rows):
        def body(c):
            c.send(20)
            c.sync()
            c.paced(rows, only=1 - stream)
            c.send(20)
        return body
    cases.append(Case("input silent mid-stream", n_silent + 40, silent(1, n_silent), stale(f"no input on {TOPICS[1]}")))
    cases.append(Case("measurement silent mid-stream", n_silent + 40, silent(0, n_silent),
                      stale(f"no input on {TOPICS[0]}")))

    def both_silent(c):
        c.send(20)
        c.sync()
        c.pause(STALE_S + 0.4)
        c.send(80)
    cases.append(Case("both streams silent mid-stream", 100, both_silent, stale("no input for")))

    # -- types and payloads ----------------------------------------------------------------
    def wrong_type(c):
        c.send(20)
        c.wrong_type_publishers()
        c.send(80)
    cases.append(Case("publishers of the wrong type on both input topics", 100, wrong_type,
                      problem("wrong_type", TOPICS[0])))

    def payload(stream, corrupt):
        def body(c):
            c.send(20)
            c.raw(stream, corrupt)
            c.send(79)
        return body
    # Cyclone's writer checks the structure of raw bytes (a truncated payload, a string
    # length beyond the data, a missing terminator: "bad parameter", nothing is sent), so
    # these are the corruptions that reach the observer: bytes a string must not hold, and
    # the values overwritten
    noise = np.random.default_rng(9).integers(0, 256, 24, dtype=np.uint8).tobytes()
    not_utf8 = lambda b: b.replace(b"dfim\x00", b"\xff\xfeim\x00")   # noqa: E731
    for name, stream, corrupt, reason, backends in (
            # rclpy deserialises in the middleware, which drops such a message before the
            # node sees it: the node is judged by the reason only on the DDS backend
            ("measurement whose frame_id is not UTF-8", 0, not_utf8, problem("malformed", TOPICS[0]), ("dds",)),
            ("input whose frame_id is not UTF-8", 1, not_utf8, problem("malformed", TOPICS[1]), ("dds",)),
            ("measurement values overwritten with 0xff bytes", 0, lambda b: b[:24] + b"\xff" * 24 + b[48:],
             problem("non_finite"), ("dds", "rclpy")),
            ("measurement values overwritten with random bytes", 0, lambda b: b[:24] + noise + b[48:],
             either(problem("non_finite"), message("implausible sample held")), ("dds", "rclpy"))):
        cases.append(Case(name, 100, payload(stream, corrupt), reason, backends=backends))

    # -- gaps --------------------------------------------------------------------------------
    for g in (10, 20, 30, 40, 50):
        cases.append(Case(f"gap of {g} samples", 100 + g, lossy(100 + g, lambda i, g=g: 20 <= i < 20 + g,
                                                                lambda i, g=g: 20 <= i < 20 + g),
                          problem("gap", f"gap of {g} samples")))
    for g in (51, 500):
        cases.append(Case(f"gap of {g} samples", 100 + g, lossy(100 + g, lambda i, g=g: 20 <= i < 20 + g,
                                                                lambda i, g=g: 20 <= i < 20 + g),
                          problem("reinitialised", f"{g} samples")))

    # -- restart ---------------------------------------------------------------------------
    def sim_restart(c):
        c.send(20)
        c.pause(0.3)
        c.t_ns = 0
    cases.append(Case("simulator restart (fresh simulator, stamps from 0)", 20, sim_restart, resync,
                      clean=1000, restart=True))
    return cases


# ------------------------------------------------------------------ data
def _plan(cases):
    """Rows of each case in one simulator run, and the run's sensor-fault schedule."""
    layout, faults, restart_faults = [], {ch: [] for ch in CHANNELS}, {}
    row = 1000                                     # skip the simulator's first second
    for k, case in enumerate(cases):
        ch = k % 3 if k % 3 != case.implausible_channel else (k + 1) % 3
        first = row
        fault_row = row + case.lead + case.rows + (0 if case.restart else case.clean)
        if case.restart:
            restart_faults = {CHANNELS[ch]: {"type": "step", "amplitude": FAULT_SIZE[ch],
                                             "start": case.clean * 1e-3, "end": (case.clean + FAULT) * 1e-3}}
            row = fault_row + RECOVER
        else:
            faults[CHANNELS[ch]].append({"type": "step", "amplitude": FAULT_SIZE[ch], "start": fault_row * 1e-3,
                                         "end": (fault_row + FAULT) * 1e-3})
            row = fault_row + FAULT + RECOVER
        layout.append((first, fault_row, ch))
    return layout, {k: v for k, v in faults.items() if v}, restart_faults, row


def _simulate(seed, faults, n):
    from dfim_fdi.registration import DfimAdapter

    b = DfimAdapter(seed, "monitoring", faults, None).next_block(n)
    return np.round(b["t"] * 1e9).astype(np.int64), b["u"], b["y"]


# ------------------------------------------------------------------ the publisher side
class Harness:
    """The test's node: publishers on the observer's inputs, /diagnostics and the fault
    estimate (raw: only its stamp is read) recorded with their arrival time."""

    def __init__(self):
        runtime.init([])
        self.msgs = msgs = runtime.messages()
        self.node = node = runtime.create_node("reliability_suite")
        q = runtime.qos.RELIABLE_KEEP_ALL
        self.vec = msgs.geometry_msgs.Vector3Stamped
        self.pubs = [node.create_publisher(self.vec, t, q) for t in TOPICS]
        self.diags: list[tuple[float, int, list]] = []       # (arrival, stamp, records)
        self.last_estimate: int | None = None
        node.create_subscription(msgs.diagnostic_msgs.DiagnosticArray, "/diagnostics",
                                 lambda m: self.diags.append((time.monotonic(), *dg.from_msg(m))), q)
        # only the newest estimate matters (has the observer taken everything?): keep-last 1
        # spares this process a callback per sample
        node.create_subscription(self.vec, "/dfim/observer/fault_estimate", self._on_estimate, 1, raw=True)
        self._out = [self.vec(), self.vec()]
        for m in self._out:
            m.header.frame_id = "dfim"

    def _on_estimate(self, data):
        sec, nsec = struct.unpack_from("<iI", bytes(data[:12]), 4)
        self.last_estimate = sec * 1_000_000_000 + nsec

    def message(self, stream, t_ns, values):
        m = self._out[stream]
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(t_ns), 1_000_000_000)
        v = m.vector
        if stream == 0:
            v.x, v.y, v.z = (float(x) for x in values)
        else:
            v.x = float(values[0])
        return m

    def publish(self, stream, t_ns, values):
        self.pubs[stream].publish(self.message(stream, t_ns, values))

    def spin(self, timeout=0.0):
        runtime.spin_once(self.node, timeout_sec=timeout)

    def wait(self, predicate, timeout):
        return runtime.spin_until(predicate, [self.node], timeout_sec=timeout)


class Cursor:
    """Walks through a case's simulator rows; ``t_ns`` is the stamp of the next row."""

    def __init__(self, h, t, U, Y, row, t_ns, helper):
        self.h, self.t, self.U, self.Y = h, t, U, Y
        self.row = row
        self.t0_ns = self.t_ns = t_ns
        self.last = None                       # (t_ns, u, y) of the last row sent
        self.helper = helper
        self.sent = 0

    def send(self, n, y=None, u=None, drop_y=None, drop_u=None):
        """The next ``n`` rows as pairs (input first), ``y``/``u`` editing a row's values,
        ``drop_y``/``drop_u(i)`` leaving out the message of the ``i``-th row."""
        h = self.h
        for i in range(n):
            uu, yy = self.U[self.row], self.Y[self.row]
            uu = u(uu) if u is not None else uu
            yy = y(yy) if y is not None else yy
            if not (drop_u and drop_u(i)):
                h.publish(1, self.t_ns, uu)
            if not (drop_y and drop_y(i)):
                h.publish(0, self.t_ns, yy)
            self.last = (self.t_ns, uu, yy)
            self.row += 1
            self.t_ns += MS
            self.sent += 1
            if self.sent % 100 == 0:
                h.spin()
                self._throttle()

    def _throttle(self):
        # at most IN_FLIGHT_NS of stamps ahead of the observer's newest estimate: a burst of
        # thousands of messages towards a busy reader only fills socket buffers (on the
        # loaded test machine the reliable protocol then took up to a minute to deliver
        # the tail of a burst)
        h = self.h
        est = h.last_estimate
        if est is not None and 0 < self.t_ns - est <= 100 * IN_FLIGHT_NS and self.t_ns - est > IN_FLIGHT_NS:
            h.wait(lambda: h.last_estimate is not None and self.t_ns - h.last_estimate <= IN_FLIGHT_NS // 2, 10)

    def again(self, streams):
        """The last pair's messages on ``streams`` once more (same stamp, same values)."""
        t_ns, u, y = self.last
        for s in sorted(streams, reverse=True):
            self.h.publish(s, t_ns, y if s == 0 else u)

    def stray(self, t_ns, streams=(0, 1)):
        """One pair stamped ``t_ns`` (the last row's values), off the stream's sequence."""
        _, u, y = self.last
        for s in sorted(streams, reverse=True):
            self.h.publish(s, t_ns, y if s == 0 else u)

    def paced(self, n, only):
        """The next ``n`` rows at the plant's rate in wall time, on stream ``only``."""
        h, start = self.h, time.monotonic()
        for i in range(n):
            while time.monotonic() < start + i * 1e-3:
                h.spin(0.0005)
            h.publish(only, self.t_ns, self.Y[self.row] if only == 0 else self.U[self.row])
            self.row += 1
            self.t_ns += MS

    def sync(self):
        """Wait until the observer has taken everything sent (its estimate of the last row)."""
        assert self.h.wait(lambda: self.h.last_estimate == self.last[0], 60), "the observer fell behind"

    def pause(self, seconds):
        self.h.wait(lambda: False, seconds)

    def raw(self, stream, corrupt):
        """The next row: its message on ``stream`` serialised, corrupted and published as
        bytes, the other one as it is."""
        h, u, y = self.h, self.U[self.row], self.Y[self.row]
        data = runtime.serialize_message(h.message(stream, self.t_ns, y if stream == 0 else u))
        for s in (1, 0):
            if s == stream:
                h.pubs[s].publish(bytes(corrupt(bytes(data))))
            else:
                h.publish(s, self.t_ns, y if s == 0 else u)
        self.last = (self.t_ns, u, y)
        self.row += 1
        self.t_ns += MS

    def wrong_type_publishers(self):
        self.helper.stdin.write("go\n")
        self.helper.stdin.flush()
        mark = len(self.h.diags)
        self.h.wait(lambda: any(problem("wrong_type", TOPICS[1])(r) for _, _, rs in self.h.diags[mark:]
                                for r in rs), 15)


# ------------------------------------------------------------------ the test
@pytest.fixture(scope="module")
def observer():
    proc = Proc([sys.executable, "-m", "fdi_monitor.nodes.entry", "dfim_observer", "--ros-args", *OBSERVER_ARGS],
                env=dict(os.environ, PYTHONUNBUFFERED="1"))
    helper = subprocess.Popen([sys.executable, "-c", WRONG_TYPE_PUBLISHER], stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, text=True)
    yield proc, helper
    for p in (helper,):
        if p.poll() is None:
            try:
                p.stdin.write("stop\n")
                p.stdin.flush()
                p.wait(timeout=20)
            except (OSError, subprocess.TimeoutExpired):
                p.kill()
                p.wait()
    proc.interrupt()


def _control_delay(monitor, t, U, Y, fault_row, ch):
    """The delay of the case's fault through the backend-free pipeline on a fresh observer
    that sees only the clean rows before it (and the fault)."""
    app = ObserverApp(ObserverConfig.from_params(preset_parameters("dfim")), monitor=monitor)
    rows = slice(fault_row - CLEAN, fault_row + FAULT)
    outs = app.core.process_batch(t[rows].tolist(), U[rows] * app.u_map.scales, Y[rows] * app.y_map.scales)
    for o in outs:
        if o.statuses and o.statuses[ch].level == dg.ERROR and o.statuses[ch].value("isolated") == "true":
            return (o.stamp_ns - t[fault_row]) * 1e-9
    return None


def test_bad_input_through_the_middleware(observer):
    t_start = time.monotonic()
    proc, helper = observer
    backend = runtime.backend()
    # the shipped monitor's plausibility limits, in topic units (speed rpm -> rad/s)
    app = ObserverApp(ObserverConfig.from_params(preset_parameters("dfim")))
    p = app.monitor.validity.plausibility
    to_topic = np.concatenate([1.0 / app.u_map.scales, 1.0 / app.y_map.scales])
    low, high = (np.asarray(a)[1:] * to_topic[1:] for a in (p.low, p.high))
    step_max = np.asarray(p.max_rate)[1:] * to_topic[1:] * 1e-3
    cases = [c for c in _cases((low, high, step_max)) if backend in c.backends]
    assert len(cases) >= 40
    only = os.environ.get("RELIABILITY_CASES")      # debugging: only the cases whose name matches
    if only:
        cases = [c for c in cases if re.search(only, c.name)]

    layout, faults, restart_faults, n_rows = _plan(cases)
    t, U, Y = _simulate(SEED, faults, n_rows)
    t_r, U_r, Y_r = _simulate(SEED + 1, restart_faults, max(c.clean for c in cases) + FAULT + 10)
    controls = [_control_delay(app.monitor, *((t_r, U_r, Y_r) if case.restart else (t, U, Y)),
                               case.clean if case.restart else fault_row, ch)
                for case, (_, fault_row, ch) in zip(cases, layout)]
    assert all(d is not None for d in controls), list(zip([c.name for c in cases], controls))

    h = Harness()
    failures = []
    report = [f"data and usual delays ready after {time.monotonic() - t_start:.1f} s; usual delays "
              f"{min(controls):.3f}-{max(controls):.3f} s"]
    try:
        assert h.wait(lambda: h.diags and h.pubs[0].get_subscription_count() > 0
                      and h.pubs[1].get_subscription_count() > 0, 60), "observer not up:\n" + proc.output
        assert helper.stdout.readline().strip() == "ready"
        t0_ns = int(t[layout[0][0]])
        for k, (case, (first, fault_row, ch), control) in enumerate(zip(cases, layout, controls)):
            mark, wall0 = len(h.diags), time.monotonic()
            c = Cursor(h, t, U, Y, first, t0_ns, helper)
            c.send(case.lead)
            case.body(c)
            if case.restart:
                c = Cursor(h, t_r, U_r, Y_r, 0, c.t_ns, helper)
                fault_row = case.clean
            else:
                assert c.row == fault_row - case.clean, case.name
            c.send(case.clean)
            fault_mark, fault_ns = len(h.diags), c.t_ns
            c.send(FAULT)
            last = c.t_ns - MS
            caught_up = h.wait(lambda: h.last_estimate == last, 60)
            h.wait(lambda: False, 0.05)
            err = _judge(case, h.diags, mark, wall0, t0_ns, fault_mark, fault_ns, ch, control, caught_up,
                         (last, h.last_estimate))
            # the next case after a gap of 5 s of stamp time: more than max_gap_samples (the
            # observer re-initialises), less than time_jump_s; and far beyond the stamps of
            # the timer's reports of this case while the next one is prepared
            t0_ns = last + 5_000 * MS
            if not proc.running():
                failures.append(f"{case.name}: the observer died:\n{proc.output[-3000:]}")
                break
            if err:
                failures.append(f"{case.name}: {err}")
                if not caught_up:
                    failures.append("observer output (end):\n" + "\n".join(proc.lines[-15:]))
            report.append(f"{time.monotonic() - wall0:5.2f} s  {case.name}: {err or 'ok'}")
    finally:
        runtime.shutdown()
    report.append(f"{len(cases)} cases in {time.monotonic() - t_start:.1f} s")
    print("\n".join(report))
    assert not failures, "\n".join(failures)
    # every status, periodic or per sample, carries the running total of the input messages
    # the middleware dropped (payloads that never reach the node: docs/reliability.md)
    without = [(st, r.message[:40]) for _, st, rs in h.diags for r in rs if r.value(dg.MIDDLEWARE_DROPPED_KEY) is None]
    assert h.diags and not without, f"{len(without)} statuses without {dg.MIDDLEWARE_DROPPED_KEY}: {without[:3]}"
    assert proc.running(), proc.output[-3000:]


def _judge(case, diags, mark, wall0, t0_ns, fault_mark, fault_ns, ch, control, caught_up, last_ns=None):
    """What went wrong in one case (None: nothing)."""
    # the statuses of the previous case still on their way (stamped before this case) are not its
    while mark < len(diags) and diags[mark][1] < t0_ns:
        mark += 1
    window = diags[mark:]
    if not caught_up:
        seen = [(st, rs[0].level, rs[0].message[:60], rs[0].value("accepted"), rs[0].value("rejected"))
                for _, st, rs in window[-5:]]
        return f"the observer did not publish an estimate for the last sample ({last_ns}); last statuses {seen}"
    if not any(case.reason(r) for _, _, rs in window for r in rs):
        msgs = sorted({r.message for _, _, rs in window for r in rs})
        return f"no status names the reason; messages seen: {msgs[:12]}"
    walls = [wall0] + [w for w, _, _ in window]
    gaps = np.diff(walls)
    if not gaps.size or gaps.max() > SILENT_MAX_S:
        at = walls[int(np.argmax(gaps))] - wall0 if gaps.size else 0.0
        return f"/diagnostics silent for {gaps.max() if gaps.size else float('inf'):.2f} s from {at:.2f} s into the case"
    false = [(st, r.name, r.message) for i, (_, st, rs) in enumerate(window, mark) for r in rs
             if r.level == dg.ERROR and (i < fault_mark or st < fault_ns)
             and channel_of(r) != case.implausible_channel]
    if false:
        return f"ERROR on fault-free data: {false[:3]}"
    hits = [st for i, (_, st, rs) in enumerate(window, mark) if i >= fault_mark and st >= fault_ns
            and rs[ch].level == dg.ERROR and rs[ch].value("isolated") == "true"]
    if not hits:
        seen = [(round((st - fault_ns) * 1e-9, 3), rs[ch].level, rs[ch].message[:60], rs[ch].value("accepted"))
                for _, st, rs in window]
        return f"fault on {CHANNELS[ch]} not detected (usual delay {control:.3f} s); statuses {seen[-12:]}"
    delay = (hits[0] - fault_ns) * 1e-9
    if delay > control + DELAY_MARGIN_S:
        seen = [(round((st - fault_ns) * 1e-9, 3), rs[ch].level, rs[ch].message[:60]) for _, st, rs in window]
        return f"fault on {CHANNELS[ch]} detected after {delay:.3f} s, usually {control:.3f} s; statuses {seen[-40:]}"
    return None
