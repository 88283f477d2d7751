"""The observer node: one fault monitor on ROS topics, a thin adapter around the pipeline.

Configured entirely by parameters (:data:`fdi_monitor.pipeline.config.PARAMETERS`); the
``<plant>_observer`` executables start it with a registered plant's preset
(:mod:`fdi_monitor.plants`), the generic ``observer`` with the parameters alone.

* inputs — a *measurement* topic (outputs ``y``) and an *input* topic (``u``), decoded with
  the backend's own message classes, then mapped, paired by stamp, checked and monitored
  by :class:`fdi_monitor.pipeline.ObserverApp` (backend-free, shared with the replay);
* outputs — per accepted sample, ``geometry_msgs/Vector3Stamped`` messages of the output
  estimate ``ŷ``, the residual, the fault estimate and the evaluated statistic, in topic
  units; and ``/diagnostics`` (one status per fault channel) at ``diagnostics_period_s``
  of stamp time and at once on any change of level, flags or reason.
* its own timer (node clock, ``stale_check_period_s``) publishes the statuses whenever
  nothing was published for a period, and STALE for a stream silent longer than
  ``stale_timeout_s``, so ``/diagnostics`` is never silent while the node lives; those
  reports are stamped on the inputs' time base (last stamp + elapsed time).
* an input-lag guard: an input message that reaches the node more than ``max_input_lag_s``
  after its publisher wrote it (middleware source timestamp) starts an overload episode:
  input is discarded unmonitored until the node is back near the present, counted as
  ``overload_dropped`` and reported as WARN ``overload: …`` (docs/reliability.md, Overload).
"""
from __future__ import annotations

import gc
import sys
import time
from typing import Any, Sequence

import numpy as np

from fdi_monitor.pipeline import ObserverApp, ObserverConfig, PARAMETERS, normalise_type, preset_parameters
from fdi_monitor.pipeline.mapping import stamp_ns
from fdi_monitor.pipeline.stale import StaleTracker
from fdi_monitor.pipeline.status import StatusRecord, stale_records, to_msg

__all__ = ["PARAMETERS", "ObserverNode", "main"]

TIMER_REPORT = ("report", "timer")
"""Value added to the statuses the timer publishes (not a sample's): readers comparing a
live run with its replay leave them out, like STALE ones."""


OVERLOAD_HOLD_S = 5.0
"""How long (node clock) after the last message discarded by the overload guard every
status still says WARN overload: the monitoring between two overload episodes describes
input that arrived late, too."""


class ObserverNode:
    """The observer node on :mod:`fdi_monitor.runtime` (rclpy or Cyclone DDS).

    Parameters
    ----------
    preset : str, optional
        A registered plant whose observer preset gives the defaults (None: generic).
    node_name : str, optional
        Default ``<preset>_observer`` or ``observer``.
    monitor : FaultMonitor, optional
        An already built monitor (tests); default: the ``monitor_file`` parameter.
    """

    def __init__(self, preset: str | None = None, node_name: str | None = None, monitor: Any | None = None):
        from fdi_monitor import runtime

        self.runtime = runtime
        self.msgs = runtime.messages()
        name = node_name or (f"{preset}_observer" if preset else "observer")
        self.node = node = runtime.create_node(name)
        defaults = preset_parameters(preset)
        params = {key: node.declare_parameter(key, defaults[key], description=desc).value
                  for key, (_, desc) in PARAMETERS.items()}
        self.config = cfg = ObserverConfig.from_params(params)
        self.app = app = ObserverApp(cfg, monitor=monitor, node_name=name)
        self.log = node.get_logger()
        self._buf: list = []
        self._max_batch = int(cfg.max_batch)
        self.batches = [0, 0, 0]   # flushes, samples, largest flush
        self._warm_up()
        qos = runtime.qos
        in_qos = qos.RELIABLE_KEEP_ALL if int(cfg.input_qos_depth) == 0 else int(cfg.input_qos_depth)
        out_qos = qos.RELIABLE_KEEP_ALL if int(cfg.output_qos_depth) == 0 else int(cfg.output_qos_depth)
        self._vec = self.msgs.geometry_msgs.Vector3Stamped
        self.pub = {k: node.create_publisher(self._vec, getattr(cfg, k + "_topic"), out_qos)
                    for k in ("estimate", "residual", "fault", "evaluation")}
        self.diag_pub = node.create_publisher(self.msgs.diagnostic_msgs.DiagnosticArray,
                                              cfg.diagnostics_topic, out_qos)
        self.stale = StaleTracker(float(cfg.stale_timeout_s), n_streams=len(app.topics))
        self._stale_logged = False
        self._last_diag = time.monotonic()
        self._unreadable: set[tuple[str, str, str]] = set()
        self._pending_unreadable: list[tuple[str, str]] = []
        self._inputs = []
        for stream, topic in enumerate(app.topics):
            cls = runtime.message_class(app.expected_types[stream])
            unreadable = (lambda kind, detail, t=topic: self._on_unreadable(t, kind, detail))
            if hasattr(cls, "deserialize"):
                # the DDS backend's IDL classes decode their own bytes: taking the bytes and
                # decoding here turns an undecodable sample into a counted input problem
                sub = node.create_subscription(cls, topic, lambda d, s=stream, c=cls: self._on_raw(s, c, d),
                                               in_qos, raw=True, on_incompatible=unreadable)
            else:
                # rclpy: a two-argument callback receives the MessageInfo (source timestamp)
                sub = node.create_subscription(
                    cls, topic, lambda m, info, s=stream: self._on_msg(s, m, info.get("source_timestamp")),
                    in_qos, on_incompatible=unreadable)
            self._inputs.append(sub)
        # the overload guard (docs/reliability.md, overload): how far behind the node is
        self._max_lag_ns = int(float(cfg.max_input_lag_s) * 1e9)
        self._resume_lag_ns = self._max_lag_ns // 10
        self._dropping = False
        self._lag_ns = 0              # the last lag measured
        self._worst_lag_ns = 0        # the largest lag of the current overload episode
        self._last_drop = None        # monotonic time of the last discarded message
        self._dropped_through_ns = None   # the latest stamp discarded (pairs it may have broken)
        self._last_dropped: list = [None] * len(app.topics)
        self._stream_behind = [False] * len(app.topics)
        self._catching_up = [False] * len(app.topics)
        app.core.overload_dropped = 0
        # the running total of input messages the middleware dropped, in every status
        app.core.middleware_dropped = 0
        self._period = float(cfg.stale_check_period_s)
        node.create_timer(self._period, self._on_timer)
        self._wrong_types: set[tuple[str, str]] = set()
        node.create_timer(1.0, self._check_graph)
        self._logged: dict[str, int] = {}
        self.log.info(f"{name}: monitor {cfg.monitor_file}, channels {list(app.channels)}, "
                      f"inputs {' + '.join(app.topics)}")

    def _warm_up(self) -> None:
        # Compile (or load from numba's cache) the monitor's kernels, of the per-sample and
        # of the batch path, before the first message: otherwise the first sample or
        # backlog stalls the node for tens of milliseconds.  The first valid sample resets
        # the monitor again (guard verdict ``reset``).
        mon = self.app.monitor
        u0 = np.zeros(len(self.app.u_map))
        y0 = np.zeros(len(self.app.y_map))
        try:
            mon.reset(u0, y0)
            mon.step(0.0, u0, y0)
            mon.reset(u0, y0)
            mon.run_batch(np.array([0.0, 1e-3]), np.stack([u0, u0]), np.stack([y0, y0]))
        except Exception as exc:  # noqa: BLE001 - a warm-up failure must not hide the real one
            self.log.warn(f"monitor warm-up failed: {exc}")

    # ------------------------------------------------------------------ input
    def _behind(self, stream: int, source_ns: int | None, payload: Any) -> bool:
        """The overload guard, per input message: whether to discard it unmonitored.

        The lag is the wall clock now minus the message's middleware source timestamp (on
        the DDS backend that of the oldest sample of the batch just taken, so an upper
        bound for the batch).  Beyond ``max_input_lag_s`` the node discards input (taken
        from the reader, so memory stays bounded, and not even decoded: far cheaper than
        monitoring it) until the lag is back under a tenth of it; the gap this leaves goes
        through the usual gap / re-initialisation and hold-off rules.  ``payload`` (the
        message, or ``(class, bytes)`` undecoded) is kept for the last message discarded
        per stream: decoded once at the end of the episode, its stamp bounds the pairs the
        drop broke (:meth:`_partner_dropped`).
        """
        if not source_ns or self._max_lag_ns <= 0:
            return False   # no source timestamp (None, or 0 from a middleware without one)
        self._lag_ns = lag = time.time_ns() - int(source_ns)
        if self._dropping:
            self._stream_behind[stream] = lag > self._resume_lag_ns
            # every stream must be back: the readers hold different backlogs, and a stream
            # monitored again while the other is still far behind would only lose partners
            # (a stream silent for longer than max_input_lag_s does not hold the others)
            if any(behind and self.stale.silent_for(k) <= self._max_lag_ns * 1e-9
                   for k, behind in enumerate(self._stream_behind)):
                self._drop_one(stream, lag, payload)
                return True
            self._caught_up(lag)
            return False
        if lag <= self._max_lag_ns:
            return False
        self._flush()   # what was taken before is monitored, in order
        self._dropping = True
        self._stream_behind = [True] * len(self._stream_behind)
        if self._last_drop is None or time.monotonic() - self._last_drop > OVERLOAD_HOLD_S:
            self._worst_lag_ns = lag   # a new episode
        self._drop_one(stream, lag, payload)
        self._set_overload_message()
        self.log.warn(self.app.core.overload_message + f" (max_input_lag_s {self._max_lag_ns / 1e9:g})")
        self._publish_timer_statuses()
        return True

    def _drop_one(self, stream: int, lag: int, payload: Any) -> None:
        self.app.core.overload_dropped += 1
        self._last_dropped[stream] = payload
        self.stale.note(None, stream)   # the stream is alive, though not monitored
        if lag > self._worst_lag_ns:
            self._worst_lag_ns = lag
        self._last_drop = time.monotonic()

    def _caught_up(self, lag: int) -> None:
        self._dropping = False
        through = None
        for k, payload in enumerate(self._last_dropped):
            self._last_dropped[k] = None
            if payload is None:
                continue
            try:
                msg = payload[0].deserialize(bytes(payload[1])) if isinstance(payload, tuple) else payload
                t_ns = stamp_ns(msg.header.stamp)
            except Exception:  # noqa: BLE001 - an undecodable payload bounds nothing
                continue
            through = t_ns if through is None else max(through, t_ns)
        if through is not None:
            self._dropped_through_ns = through
            # messages waiting since before the episode for partners it discarded
            self.app.core.overload_dropped += self.app.sync.discard_through(through)
            self._catching_up = [True] * len(self._catching_up)
        self.log.info(f"overload: caught up ({lag / 1e9:.2f} s behind), "
                      f"{self.app.core.overload_dropped} input messages dropped so far")

    def _partner_dropped(self, stream: int, msg: Any) -> bool:
        """After an overload episode: a message stamped no later than the last one dropped
        may have lost its partner on the other stream to the drop; it is discarded too
        (counted as overload, not as unpaired), until every stream is past that stamp."""
        try:
            t_ns = stamp_ns(msg.header.stamp)
        except (AttributeError, TypeError, ValueError):
            return False
        if t_ns <= self._dropped_through_ns:
            self.app.core.overload_dropped += 1
            self.stale.note(None, stream)
            return True
        self._catching_up[stream] = False
        if not any(self._catching_up):
            self._dropped_through_ns = None
        return False

    def _set_overload_message(self) -> None:
        core = self.app.core
        if self._dropping or (self._last_drop is not None and time.monotonic() - self._last_drop <= OVERLOAD_HOLD_S):
            core.overload_message = (f"overload: input {self._worst_lag_ns / 1e9:.1f} s behind, "
                                     f"{core.overload_dropped} samples dropped")
        else:
            core.overload_message = None

    def _on_raw(self, stream: int, cls: Any, data: bytes) -> None:
        if self._behind(stream, self.runtime.source_timestamp_ns(self._inputs[stream]), (cls, data)):
            return
        try:
            msg = cls.deserialize(bytes(data))
        except Exception as exc:  # noqa: BLE001 - any decoding failure is a counted input problem
            self._flush()   # keep the order of events
            self._emit_all(self.app.process([self.app.malformed(stream, self.app.expected_types[stream], exc)]))
            self.stale.note(self.app.core.last_stamp, stream)
            return
        self._on_msg(stream, msg)

    def _on_msg(self, stream: int, msg: Any, source_ns: int | None = None) -> None:
        if source_ns and self._behind(stream, source_ns, msg):
            return
        if self._dropped_through_ns is not None and self._partner_dropped(stream, msg):
            return
        self._buf.extend(self.app.samples_from_message(stream, msg))
        # with a backlog (partners already waiting) keep collecting, then one batch
        if not (self.app.backlogged() and len(self._buf) < self._max_batch):
            self._flush()
        self.stale.note(self.app.core.last_stamp, stream)

    def _flush(self) -> None:
        if not self._buf:
            return
        buf, self._buf = self._buf, []
        b = self.batches
        b[0] += 1
        b[1] += len(buf)
        b[2] = max(b[2], len(buf))
        self._emit_all(self.app.process(buf))
        if self._pending_unreadable:
            self._report_unreadable()

    # ------------------------------------------------------------------ output
    def _emit_all(self, outcomes) -> None:
        for outcome in outcomes:
            v = outcome.verdict
            if v.kind is not None:
                self._log_problem(v.kind, v.detail)
            # /diagnostics first: it is the latency-critical output (fault flags)
            if outcome.statuses is not None:
                self._publish_statuses(outcome.statuses, outcome.stamp_ns)
            values = self.app.outputs_of(outcome)
            if values is not None:
                sec, nanosec = divmod(outcome.stamp_ns, 1_000_000_000)
                frame = self.config.plant
                for key, (x, y, z) in values.items():
                    m = self._vec()
                    m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id = sec, nanosec, frame
                    m.vector.x, m.vector.y, m.vector.z = x, y, z
                    self.pub[key].publish(m)

    def _publish_statuses(self, records: list[StatusRecord], stamp_ns: int) -> None:
        self.diag_pub.publish(to_msg(records, stamp_ns, self.msgs))
        self._last_diag = time.monotonic()

    def _log_problem(self, kind: str, detail: str) -> None:
        # the first occurrences of each kind, then every 1000th: a flood of bad input must not
        # become a flood of log lines (the counters carry the exact numbers)
        n = self._logged.get(kind, 0) + 1
        self._logged[kind] = n
        if n <= 5 or n % 1000 == 0:
            self.log.warn(f"input problem #{n} ({kind}): {detail}")

    # ------------------------------------------------------------------ timers
    def _count_dropped(self) -> None:
        # the middleware's own counts (cumulative): read on the timer, shown in every status
        self.app.core.middleware_dropped = sum(self.runtime.lost_count(sub) for sub in self._inputs)

    def _on_timer(self) -> None:
        self._count_dropped()
        self._flush()   # never leave paired samples waiting for a batch that does not come
        st = self.stale
        idle = float(self.config.idle_exit_s)
        if idle > 0 and st.ever_received and st.silent_for() > idle:
            self.log.info(f"no input for {st.silent_for():.1f} s (idle_exit_s {idle:g}): exiting after "
                          f"{self.app.core.guard.counts['received']} samples")
            self.flush()
            self.runtime.request_shutdown()
            return
        core = self.app.core
        stamp = st.stale_stamp_ns()
        silent = st.silent_streams()
        if silent:
            topics = self.app.topics
            which = "" if len(silent) == len(topics) else ", ".join(topics[s] for s in silent)
            silence = max(st.silent_for(s) for s in silent)
            recs = stale_records(core.compose(stamp), silence, st.timeout_s, st.ever_received, which)
            if not self._stale_logged:
                self.log.warn(recs[0].message)
                self._stale_logged = True
            self._publish_statuses(recs, stamp)
            return
        self._stale_logged = False
        was_overloaded = core.overload_message is not None
        self._set_overload_message()
        if time.monotonic() - self._last_diag >= self._period or (was_overloaded and core.overload_message is None):
            self._publish_timer_statuses()

    def _publish_timer_statuses(self) -> None:
        core = self.app.core
        stamp = self.stale.stale_stamp_ns()
        recs = core.compose(stamp)
        for r in recs:
            r.values.append(TIMER_REPORT)
        self._publish_statuses(recs, stamp)

    def _check_graph(self) -> None:
        """A publisher of another type on an input topic can never be matched (DDS types
        differ), so its messages cannot even arrive: seen in the graph, it is reported once
        per (topic, type) as a ``wrong_type`` input problem."""
        try:
            graph = dict(self.node.get_topic_names_and_types())
        except Exception:  # noqa: BLE001 - graph introspection is best effort
            return
        for stream, topic in enumerate(self.app.topics):
            want = self.app.expected_types[stream]
            for t in graph.get(topic, []):
                if normalise_type(t) != want and (topic, t) not in self._wrong_types:
                    self._wrong_types.add((topic, t))
                    self._flush()
                    # a live-only event (a bag holds no trace of it): no sample counted
                    self._emit_all([self.app.core.note_problem(
                        "wrong_type", f"a publisher of {t} on {topic} (expected {want}): its messages cannot be received")])

    #: Names under which the middleware's reports are counted and shown in /diagnostics.
    _UNREADABLE_KINDS = {"incompatible_qos": "incompatible_qos", "incompatible_type": "incompatible_type",
                         "lost": "dropped_by_middleware"}

    def _on_unreadable(self, topic: str, kind: str, detail: str) -> None:
        """A publisher the input subscription on ``topic`` cannot read (QoS, data
        representation, type structure), or data the middleware dropped: reported once per
        (topic, kind, publisher) as an input problem with the middleware's reason.  Another
        type name is left to :meth:`_check_graph` (``wrong_type``, once per topic and type)."""
        shown = self._UNREADABLE_KINDS.get(kind)
        if kind == "lost":
            self._count_dropped()
        if shown is None or (topic, kind, detail) in self._unreadable:
            return
        self._unreadable.add((topic, kind, detail))
        self.log.warn(f"input problem ({shown}): {topic}: {detail}")
        self._pending_unreadable.append((shown, f"{topic}: {detail}"))
        self._flush()
        self._report_unreadable()

    def _report_unreadable(self) -> None:
        # Statuses need a time base (the inputs' stamps): a publisher found before the first
        # sample is reported with it.  Each report is published at once, even when the
        # previous one had the same kind, so that every reason reaches /diagnostics; like the
        # timer's, these statuses are not a sample's (a bag holds no trace of the event).
        core = self.app.core
        while self._pending_unreadable and core.last_stamp is not None:
            kind, detail = self._pending_unreadable.pop(0)
            outcome = core.note_problem(kind, detail)
            stamp = outcome.stamp_ns if outcome.stamp_ns is not None else core.last_stamp
            records = core.compose(stamp)
            for r in records:
                r.values.append(TIMER_REPORT)
            self._publish_statuses(records, stamp)

    # ------------------------------------------------------------------ end
    def summary(self) -> str:
        c = self.app.core.guard.counts
        n, k, big = self.batches
        return (f"{c['received']} samples received, {c['accepted']} accepted, {c['rejected']} rejected; "
                f"{n} flushes (mean {k / max(n, 1):.2f} samples, largest {big})")

    def flush(self, timeout_s: float = 10.0) -> None:
        """Wait until reliable subscribers acknowledged every output (before exiting)."""
        from fdi_monitor import runtime

        for pub in list(self.pub.values()) + [self.diag_pub]:
            runtime.wait_for_acknowledgments(pub, timeout_s)


def main(argv: Sequence[str] | None = None, preset: str | None = None) -> int:
    """Console entry: ``<plant>_observer`` (``preset``) or ``observer`` (``--ros-args`` accepted)."""
    from fdi_monitor import runtime

    runtime.init(args=list(sys.argv if argv is None else argv))
    runtime.announce_backend(preset + "_observer" if preset else "observer")
    try:
        node = ObserverNode(preset)
        # Everything loaded so far (numpy, numba, the monitor, the middleware: ~10⁵ objects)
        # lives as long as the process: move it out of the cyclic collector's reach, so that
        # the collections triggered by the per-sample allocations stay short.
        gc.collect()
        gc.freeze()
        runtime.spin(node.node)
        node._flush()
        node.flush(5.0)
        node.log.info(node.summary())
    except KeyboardInterrupt:
        pass
    except (runtime.RosArgsError, runtime.ParameterError, ValueError, KeyError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    finally:
        runtime.shutdown()
    return 0
