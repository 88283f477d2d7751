"""The generic observer node: one fault monitor (CONTRACTS.md "Monitor") on ROS topics.

Configured entirely by parameters (``PARAMETERS``; ``dfim_observer`` and
``satellite_observer`` are the presets in :data:`PRESETS`):

* inputs — a *measurement* topic (outputs ``y``) and an *input* topic (``u``), each with a
  message type, one field path per vector entry and the topic-side unit of each entry;
  the model-side units convert them (rad/s on topics ↔ rpm in the DFIM model).  When both
  are the same topic, one message carries ``(u, y)``; otherwise messages are paired by
  exact header stamp (:class:`PairSync`).
* outputs — per accepted sample, ``geometry_msgs/Vector3Stamped`` messages of the output
  estimate ``ŷ``, the residual, the fault estimate (``MonitorStep.fault_estimate``) and the
  evaluated test statistic, in topic units; and ``/diagnostics`` (one status per fault
  channel, :mod:`fdi_monitor.nodes.diagnostics`) at ``diagnostics_period_s`` of stamp time
  and immediately on any change of level, flags or reason; STALE when the inputs have been
  silent longer than ``stale_timeout_s``.

Everything between "message received" and "statuses composed" is backend-free
(:class:`ObserverApp`, :class:`fdi_monitor.nodes.observer_core.ObserverCore`) and is reused
verbatim by the offline replay (:mod:`fdi_monitor.replay`), so a live run and its replay
agree sample for sample.  Time comes from message stamps only; the wall clock is used for
nothing but the silence (STALE) check.
"""
from __future__ import annotations

import functools
import gc
import struct
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from fdi_monitor.nodes import diagnostics as dg
from fdi_monitor.nodes import fastcdr
from fdi_monitor.nodes.fastcdr import FAST_TYPES, CdrDecodeError, decode as fast_decode, encode_vector3_stamped
from fdi_monitor.nodes.io_mapping import Extracted, StreamMapping, stamp_ns, unit_factor
from fdi_monitor.nodes.observer_core import ObserverCore, Outcome

__all__ = ["PARAMETERS", "PRESETS", "ObserverConfig", "ObserverApp", "PairSync", "ObserverNode",
           "main", "resolve_config_file"]

VEC3 = "geometry_msgs/msg/Vector3Stamped"
_VEC_FIELDS = ["vector.x", "vector.y", "vector.z"]

# name → (default of the generic node, description).  Presets override defaults only.
PARAMETERS: dict[str, tuple[Any, str]] = {
    "monitor_file": ("dfim_monitor.yaml", "Monitor file (CONTRACTS.md 'Monitor'); a bare name is looked up in the package's config/ directory, a relative path against the working directory."),
    "plant": ("dfim", "Plant name, used as DiagnosticStatus.hardware_id."),
    "measurement_topic": ("/dfim/measurement", "Topic carrying the measured outputs y."),
    "measurement_type": (VEC3, "Message type of measurement_topic."),
    "measurement_fields": (list(_VEC_FIELDS), "Field path of each output y_j in the measurement message."),
    "measurement_units": (["rad/s", "A", "A"], "Unit of each measurement field on the topic (SI)."),
    "model_output_units": (["rpm", "A", "A"], "Unit of each output in the model (conversion topic → model)."),
    "input_topic": ("/dfim/input", "Topic carrying the inputs u (equal to measurement_topic: one message carries both)."),
    "input_type": (VEC3, "Message type of input_topic."),
    "input_fields": (["vector.x"], "Field path of each input u_i in the input message."),
    "input_units": (["Hz"], "Unit of each input field on the topic."),
    "model_input_units": (["Hz"], "Unit of each input in the model."),
    "fault_units": (["rad/s", "A", "A"], "Topic-side unit of each fault channel's residual, evaluation and fault estimate."),
    "model_fault_units": (["rpm", "A", "A"], "Model-side unit of each fault channel's fault signal."),
    "estimate_topic": ("/dfim/observer/output_estimate", "Output estimate ŷ (Vector3Stamped, topic units)."),
    "residual_topic": ("/dfim/observer/residual", "Residual y − ŷ (Vector3Stamped, topic units)."),
    "fault_topic": ("/dfim/observer/fault_estimate", "Fault estimate (MonitorStep.fault_estimate, Vector3Stamped, topic units)."),
    "evaluation_topic": ("/dfim/observer/evaluation", "Evaluated residual compared with the thresholds (Vector3Stamped, topic units)."),
    "diagnostics_topic": ("/diagnostics", "diagnostic_msgs/DiagnosticArray output."),
    "stale_timeout_s": (1.0, "Input silence (node clock) after which every channel is STALE."),
    "stale_check_period_s": (0.2, "How often the silence is checked (node clock)."),
    "idle_exit_s": (0.0, "Exit after this much input silence following the last message (0: never); for batch-like runs (demo)."),
    "max_gap_samples": (50, "A gap of more missing samples re-initialises observer and evaluation from the next valid sample."),
    "warn_hold_s": (1.0, "How long (stamp time) a channel stays at least WARN after an input problem."),
    "diagnostics_period_s": (0.1, "Diagnostics publication period in stamp time (also published at once on any change)."),
    "max_batch": (256, "When input queues up (a backlog), up to this many samples go through the monitor's batch path at once (same numbers as step by step); 1 = always one by one."),
    "sync_queue": (100000, "Most messages of one stream kept waiting for their partner (same stamp) while the other stream lags behind (a memory bound; the executor may deliver long runs of one topic)."),
    "input_qos_depth": (0, "Input subscription history: 0 = reliable keep-all (loss-free), N = reliable keep-last N."),
    "output_qos_depth": (0, "Output publisher history: 0 = reliable keep-all (loss-free towards a recorder), N = reliable keep-last N."),
}

PRESETS: dict[str, dict[str, Any]] = {
    "dfim": {},
    "satellite": {
        "monitor_file": "satellite_monitor.yaml",
        "plant": "satellite",
        "measurement_topic": "/satellite/imu",
        "measurement_type": "sensor_msgs/msg/Imu",
        "measurement_fields": ["angular_velocity.x", "angular_velocity.y", "angular_velocity.z"],
        "measurement_units": ["rad/s", "rad/s", "rad/s"],
        "model_output_units": ["rad/s", "rad/s", "rad/s"],
        "input_topic": "/satellite/torque_command",
        "input_type": "geometry_msgs/msg/WrenchStamped",
        "input_fields": ["wrench.torque.x", "wrench.torque.y", "wrench.torque.z"],
        "input_units": ["N·m", "N·m", "N·m"],
        "model_input_units": ["N·m", "N·m", "N·m"],
        "fault_units": ["N·m", "N·m", "N·m"],
        "model_fault_units": ["N·m", "N·m", "N·m"],
        "estimate_topic": "/satellite/observer/output_estimate",
        "residual_topic": "/satellite/observer/residual",
        "fault_topic": "/satellite/observer/fault_estimate",
        "evaluation_topic": "/satellite/observer/evaluation",
    },
}


def preset_parameters(preset: str) -> dict[str, Any]:
    """The full parameter set of a preset (generic defaults overridden by the preset)."""
    if preset not in PRESETS:
        raise ValueError(f"observer preset {preset!r}: expected one of {sorted(PRESETS)}")
    params = {k: v[0] for k, v in PARAMETERS.items()}
    params.update(PRESETS[preset])
    return params


def resolve_config_file(name: str) -> Path:
    """A bare file name → the shipped ``config/`` file; any path → as given (must exist)."""
    p = Path(name).expanduser()
    if p.is_file():
        return p.resolve()
    if len(p.parts) == 1:
        from fdi_monitor.resources import config_path

        return config_path(name)
    raise FileNotFoundError(f"parameter `monitor_file` = {name!r}: file not found")


@dataclass
class ObserverConfig:
    """Validated parameter set of the observer node."""

    params: dict[str, Any]

    @classmethod
    def from_params(cls, params: dict[str, Any]) -> "ObserverConfig":
        unknown = set(params) - set(PARAMETERS)
        if unknown:
            raise ValueError(f"observer node: unknown parameter(s) {sorted(unknown)}; "
                             f"known: {sorted(PARAMETERS)}")
        full = {k: v[0] for k, v in PARAMETERS.items()}
        full.update(params)
        for key in ("stale_timeout_s", "stale_check_period_s"):
            if not float(full[key]) > 0:
                raise ValueError(f"parameter `{key}` = {full[key]!r}: must be > 0")
        for key in ("warn_hold_s", "diagnostics_period_s"):
            if not float(full[key]) >= 0:
                raise ValueError(f"parameter `{key}` = {full[key]!r}: must be ≥ 0")
        if not float(full["idle_exit_s"]) >= 0:
            raise ValueError(f"parameter `idle_exit_s` = {full['idle_exit_s']!r}: must be ≥ 0")
        if int(full["max_batch"]) != full["max_batch"] or int(full["max_batch"]) < 1:
            raise ValueError(f"parameter `max_batch` = {full['max_batch']!r}: must be an integer ≥ 1")
        for key in ("max_gap_samples", "sync_queue", "input_qos_depth", "output_qos_depth"):
            if int(full[key]) != full[key] or int(full[key]) < 0:
                raise ValueError(f"parameter `{key}` = {full[key]!r}: must be an integer ≥ 0")
        for a, b in (("measurement_fields", "measurement_units"), ("measurement_fields", "model_output_units"),
                     ("input_fields", "input_units"), ("input_fields", "model_input_units"),
                     ("fault_units", "model_fault_units")):
            if len(full[a]) != len(full[b]):
                raise ValueError(f"parameters `{a}` ({len(full[a])} entries) and `{b}` "
                                 f"({len(full[b])} entries) must have the same length")
        return cls(full)

    def __getattr__(self, name: str) -> Any:
        try:
            return self.params[name]
        except KeyError:
            raise AttributeError(name) from None


class PairSync:
    """Pair two streams (measurement, input) by exact header stamp.

    Each stream arrives in stamp order (one reliable publisher), but the two streams may be
    delivered in long runs of one and then the other (an executor draining a backlog), so
    a message waits for its partner however many messages of its own stream come in
    between.  It is given up — reported as ``unpaired``, never silently dropped — when the
    *other* stream has already delivered a later stamp (its partner can no longer come), or
    when more than ``queue`` messages are waiting (a silent partner stream).
    """

    def __init__(self, queue: int):
        self.queue = max(1, int(queue))
        self._pending: list[dict[int, Any]] = [{}, {}]
        self._latest: list[int | None] = [None, None]

    def add(self, stream: int, t_ns: int, item: Any) -> tuple[Any, Any] | None | list:
        other = 1 - stream
        mine, theirs = self._pending[stream], self._pending[other]
        latest = self._latest[stream]
        if latest is not None and t_ns <= latest:
            # judged on this stream's own sequence only, so the verdict does not depend on how
            # the two streams happen to interleave (live and replay agree)
            return [("duplicate" if t_ns == latest else "out_of_order", t_ns)]
        evicted: list[int] = []
        # the other stream's messages older than this stamp lost their partner for good
        # (pending dicts are in stamp order: each stream is checked to be increasing above)
        while theirs:
            old = next(iter(theirs))
            if old >= t_ns:
                break
            theirs.pop(old)
            evicted.append(old)
        self._latest[stream] = t_ns
        if t_ns in theirs:
            mate = theirs.pop(t_ns)
            pair = (item, mate) if stream == 0 else (mate, item)
            return [("pair", pair)] + [("unpaired", e) for e in evicted]
        if self._latest[other] is not None and t_ns < self._latest[other]:
            evicted.append(t_ns)  # the partner stream is past this stamp already
        else:
            mine[t_ns] = item
        while len(mine) > self.queue:
            old = next(iter(mine))
            mine.pop(old)
            evicted.append(old)
        return [("unpaired", e) for e in evicted]

    # The two outcomes of add() that report nothing, for the observer node's fast lane: each
    # either applies (and changes the state exactly as add() would) or changes nothing.
    def store_alone(self, stream: int, t_ns: int, item: Any) -> bool:
        """:meth:`add` when nothing waits on either stream and ``t_ns`` is in order on both:
        ``item`` is kept for its partner.  False (nothing changed) in any other case."""
        mine, theirs = self._pending[stream], self._pending[1 - stream]
        latest, other = self._latest[stream], self._latest[1 - stream]
        if mine or theirs or (latest is not None and t_ns <= latest) or (other is not None and t_ns < other):
            return False
        self._latest[stream] = t_ns
        mine[t_ns] = item
        return True

    def sole_partner(self, stream: int, t_ns: int) -> Any | None:
        """The partner waiting for a message stamped ``t_ns`` on ``stream`` when it is the only
        message waiting and ``t_ns`` is in order on ``stream``, else None; changes nothing
        (:meth:`take_partner` completes the pairing)."""
        theirs = self._pending[1 - stream]
        if self._pending[stream] or len(theirs) != 1:
            return None
        latest = self._latest[stream]
        if latest is not None and t_ns <= latest:
            return None
        return theirs.get(t_ns)

    def take_partner(self, stream: int, t_ns: int) -> Any:
        """:meth:`add`'s pairing for a partner :meth:`sole_partner` found (nothing to evict)."""
        self._latest[stream] = t_ns
        return self._pending[1 - stream].pop(t_ns)


class _LaneReader:
    """The fast lane's reader of one input topic: one ``struct`` unpacks everything
    :func:`fastcdr.decode_flat` checks and the mapped doubles, for the frame_id it learnt
    from the topic's first valid message (a publisher's frame_id is fixed in practice)."""

    __slots__ = ("type_name", "indices", "n_doubles", "scales", "struct", "slen", "frame", "selection")

    def __init__(self, type_name: str, indices: tuple, scales: tuple | None):
        self.type_name = type_name
        self.indices = indices
        self.n_doubles = fastcdr._NDOUBLES[type_name]
        self.scales = scales
        self.struct = None             # learnt from the first valid message
        self.slen = -1
        self.frame = b""
        self.selection = None

    def learn(self, data: bytes) -> None:
        """Fit the reader to ``data`` if it is a valid message (else leave it as it is)."""
        try:
            fastcdr.decode_flat(self.type_name, data)
            _, _, slen = fastcdr._STAMP.unpack_from(data, 4)
        except (CdrDecodeError, struct.error):
            return
        self.struct, self.selection = fastcdr.flat_selector(slen, self.n_doubles, self.indices)
        self.slen, self.frame = slen, bytes(data[16:16 + slen - 1])

    def read(self, data: bytes) -> tuple[int, list] | None:
        """``(stamp ns, mapped values in model units)``, or None when the message is not for
        the lane: not of the learnt layout (it is learnt from then), or a value not finite."""
        st = self.struct
        try:
            if st is None:
                raise struct.error
            r = st.unpack_from(data)
        except struct.error:
            self.learn(data)
            return None
        if r[0] != b"\x00\x01" or r[3] != self.slen or r[4] != self.frame:
            self.learn(data)
            return None
        sel = self.selection
        vals = list(r[5:]) if sel is None else [r[5 + i] for i in sel]
        sc = self.scales
        if sc is not None:
            vals = [v * f for v, f in zip(vals, sc)]
        total = sum(vals)
        if total - total != 0.0:
            return None            # a NaN or an infinity: the generic path words it
        return r[1] * 1_000_000_000 + r[2], vals


class ObserverApp:
    """Message handling without middleware: mapping, pairing, guard, monitor, statuses.

    ``handle(stream, msg, type_name)`` is called for every received message
    (``stream`` 0 = measurement, 1 = input) and returns the resulting
    :class:`~fdi_monitor.nodes.observer_core.Outcome` list (usually zero or one).
    """

    def __init__(self, config: ObserverConfig, monitor: Any | None = None,
                 node_name: str = "observer", sample_time: float | None = None):
        self.config = cfg = config
        if monitor is None:
            from fdi_monitor.monitor import load_monitor

            monitor = load_monitor(resolve_config_file(cfg.monitor_file))
        self.monitor = monitor
        self.channels = tuple(getattr(monitor, "channels", None) or
                              getattr(monitor.observer, "fault_names"))
        if len(self.channels) != len(cfg.fault_units):
            raise ValueError(f"parameter `fault_units` has {len(cfg.fault_units)} entries but the "
                             f"monitor has {len(self.channels)} channels {list(self.channels)}")
        if len(cfg.measurement_fields) > 3 or len(self.channels) > 3:
            raise ValueError("observer node publishes Vector3Stamped outputs: at most 3 outputs "
                             f"and 3 fault channels (got {len(cfg.measurement_fields)} and "
                             f"{len(self.channels)})")
        names = list(getattr(monitor.observer, "output_names", cfg.measurement_fields))
        self.y_map = StreamMapping(cfg.measurement_fields, cfg.measurement_units,
                                   cfg.model_output_units, names=names)
        self.u_map = StreamMapping(cfg.input_fields, cfg.input_units, cfg.model_input_units)
        self.single = cfg.input_topic == cfg.measurement_topic
        self.sync = PairSync(cfg.sync_queue)
        self.expected_types = (cfg.measurement_type, cfg.input_type)
        fault_scale = [unit_factor(m, t) for m, t in zip(cfg.model_fault_units, cfg.fault_units)]
        ts = sample_time if sample_time is not None else float(monitor.observer.sample_time)
        self.core = ObserverCore(monitor, self.channels, ts, node_name=node_name,
                                 hardware_id=cfg.plant, n_outputs=len(self.y_map),
                                 fault_scale=fault_scale, fault_units=cfg.fault_units,
                                 max_gap_samples=int(cfg.max_gap_samples),
                                 warn_hold_s=float(cfg.warn_hold_s),
                                 diagnostics_period_s=float(cfg.diagnostics_period_s))
        self.y_to_topic = 1.0 / self.y_map.scales
        self.fault_to_topic = np.asarray(fault_scale)
        self._out_sizes: tuple | None = None     # output_cdr's layout, set on first use
        self._out_scale = np.zeros(0)

    # A "sample" is (t_ns, u, y, problem, detail, bad_outputs) ready for the core.
    def samples_from(self, stream: int, msg: Any, type_name: str | None = None) -> list[tuple]:
        """Turn one received message into zero or more samples for the core."""
        want = self.expected_types[stream]
        if type_name is not None and _norm(type_name) != _norm(want):
            return [(None, None, None, "wrong_type",
                     f"message of type {type_name} on {self._topic(stream)}, expected {want}", ())]
        try:
            t_ns = stamp_ns(msg.header.stamp)
        except (AttributeError, TypeError, ValueError):
            return [(None, None, None, "wrong_type" if type_name is None else "malformed",
                     f"message on {self._topic(stream)} has no header stamp "
                     f"(type {type(msg).__name__}, expected {want})", ())]
        if self.single:
            y, u = self.y_map.extract(msg), self.u_map.extract(msg)
            return [self._combine(t_ns, y, u)]
        ex = (self.y_map if stream == 0 else self.u_map).extract(msg)
        return self._paired(stream, t_ns, ex)

    def _paired(self, stream: int, t_ns: int, ex: Extracted) -> list[tuple]:
        out = []
        for kind, payload in self.sync.add(stream, t_ns, ex):
            if kind == "pair":
                y, u = payload
                out.append(self._combine(t_ns, y, u))
            elif kind in ("duplicate", "out_of_order"):
                # no stamp for the guard: a stream's own repeat must not move the pair clock
                out.append((None, None, None, kind,
                            f"stamp {t_ns * 1e-9:.6f} s on {self._topic(stream)} "
                            f"{'repeated' if kind == 'duplicate' else 'older than the previous one'}", ()))
            else:
                out.append((None, None, None, "unpaired",
                            f"message stamped {payload * 1e-9:.6f} s has no partner message "
                            f"with the same stamp", ()))
        return out

    def flat_plan(self, stream: int, type_name: str) -> tuple | None:
        """Where the mapped fields of ``stream`` sit in :func:`fastcdr.decode_flat`'s doubles:
        ``(indices, scales or None)`` per mapping used by the stream (y and u for a single
        topic), or None when a field is not one of them (then the generic path is used)."""
        if _norm(type_name) != _norm(self.expected_types[stream]) or type_name not in FAST_TYPES:
            return None
        nd = fastcdr._NDOUBLES[type_name]
        probe = fastcdr.namespace_of(type_name, 0, 0, "", tuple(float(i) for i in range(nd)))
        maps = (self.y_map, self.u_map) if self.single else ((self.y_map if stream == 0 else self.u_map),)
        plan = []
        for mp in maps:
            try:
                ex = StreamMapping(mp.fields, scales=[1.0] * len(mp)).extract(probe)
            except Exception:  # noqa: BLE001 - no fast plan: the generic path handles it
                return None
            if ex.problem is not None:
                return None
            idx = tuple(int(v) for v in ex.values)
            if any(float(i) != v for i, v in zip(idx, ex.values)):
                return None
            plan.append((idx, None if mp._identity else tuple(float(v) for v in mp.scales)))
        return tuple(plan)

    def samples_from_flat(self, stream: int, t_ns: int, doubles: tuple, plan: tuple) -> list[tuple] | None:
        """:meth:`samples_from` for a message already decoded by :func:`fastcdr.decode_flat`
        (same samples, same pairing).  None when a value is not finite: the caller then takes
        the generic path, which words the problem.

        The per-message path of the live node: plain Python floats (the monitor takes any
        sequence; numpy arrays of three numbers cost more to make than they save)."""
        exs = []
        for idx, scales in plan:
            if scales is None:
                vals = [doubles[i] for i in idx]
            else:
                vals = [doubles[i] * f for i, f in zip(idx, scales)]
            total = sum(vals)
            if total - total != 0.0:
                # a NaN or an infinity (or finite values whose sum overflows): the generic
                # path checks each value and words the problem
                return None
            exs.append(Extracted(vals))
        if self.single:
            return [self._combine(t_ns, exs[0], exs[1])]
        return self._paired(stream, t_ns, exs[0])

    def malformed(self, stream: int, type_name: str, exc: Exception) -> Outcome:
        """An undecodable message (same text live and in replay)."""
        return self.core.offer(None, None, None, "malformed",
                               f"undecodable {type_name} on {self._topic(stream)}: {exc}")

    def _topic(self, stream: int) -> str:
        return self.config.measurement_topic if stream == 0 else self.config.input_topic

    def _combine(self, t_ns, y, u) -> tuple:
        for ex, is_y in ((y, True), (u, False)):
            if ex.problem is not None:
                bad = ex.bad_channels if (is_y and ex.problem == "non_finite") else ()
                where = "measurement" if is_y else "input"
                return (t_ns, None, None, ex.problem, f"{where}: {ex.detail}", bad)
        return (t_ns, u.values, y.values, None, "", ())

    BACKLOG = 8

    def backlogged(self) -> bool:
        """At least :attr:`BACKLOG` messages of one topic wait for their partner: the
        executor is draining a queue (it takes one topic's queued messages, then the
        other's), so the samples paired so far can wait for a batch.  A lag of a sample or
        two (normal operation) is not a backlog: those samples go one by one, with no wait."""
        return not self.single and (len(self.sync._pending[0]) >= self.BACKLOG
                                    or len(self.sync._pending[1]) >= self.BACKLOG)

    def process(self, samples: list[tuple]) -> list[Outcome]:
        """Samples → outcomes: one by one through ``step`` for a single sample, else through
        the monitor's batch path (``ObserverCore.process_batch``, the same numbers)."""
        if len(samples) == 1:
            t_ns, u, y, problem, detail, bad = samples[0]
            return [self.core.offer(t_ns, u, y, problem, detail, bad)]
        K = len(samples)
        U = np.zeros((K, len(self.u_map)))
        Y = np.zeros((K, len(self.y_map)))
        for k, smp in enumerate(samples):
            if smp[1] is not None:
                U[k] = smp[1]
                Y[k] = smp[2]
        return self.core.process_batch([smp[0] for smp in samples], U, Y,
                                       [(smp[3], smp[4], smp[5]) for smp in samples])

    def handle(self, stream: int, msg: Any, type_name: str | None = None) -> list[Outcome]:
        """Live path: every sample goes through ``ObserverCore.offer`` (monitor ``step``)."""
        out = []
        for t_ns, u, y, problem, detail, bad in self.samples_from(stream, msg, type_name):
            out.append(self.core.offer(t_ns, u, y, problem, detail, bad))
        return out

    OUTPUT_KEYS = ("estimate", "residual", "fault", "evaluation")

    def output_cdr(self, outcome: Outcome) -> list[tuple[str, bytes]] | None:
        """The four output messages of one accepted sample, ``(key, Vector3Stamped CDR)`` in
        :attr:`OUTPUT_KEYS` order: the values of :meth:`outputs_of`, stamped like the sample.
        The live node publishes these and the replay writes them (one encoding for both)."""
        s = outcome.step
        if s is None:
            return None
        parts = (s.y_hat, s.residual, s.fault_estimate, s.evaluation)
        sizes = tuple(len(p) for p in parts)
        if sizes != self._out_sizes:
            self._out_sizes = sizes
            self._out_scale = np.concatenate([self.y_to_topic[:sizes[0]], self.y_to_topic[:sizes[1]],
                                              self.fault_to_topic[:sizes[2]], self.fault_to_topic[:sizes[3]]])
        # one multiplication for all four vectors (element for element the products of
        # outputs_of), then Python floats for the encoder
        flat = (np.concatenate(parts) * self._out_scale).tolist()
        sec, nanosec = divmod(outcome.stamp_ns, 1_000_000_000)
        frame = self.config.plant
        out, i = [], 0
        for key, n in zip(self.OUTPUT_KEYS, sizes):
            v = flat[i:i + n] + [0.0] * (3 - n)
            i += n
            out.append((key, encode_vector3_stamped(sec, nanosec, frame, v[0], v[1], v[2])))
        return out

    def enable_flat(self) -> Any | None:
        """Set up the core's fast lane (:meth:`ObserverCore.offer_flat`): a ``FlatStepper``
        whose products are the twelve numbers of :meth:`output_cdr` (the four vectors, padded
        with 0.0 to three entries) followed by the status texts' numbers.  Returns the
        stepper (its ``u``, ``y`` take the sample), or None when this monitor has no flat
        step or its sizes are not those the generic path handles without an error."""
        mon = self.monitor
        make = getattr(mon, "flat_stepper", None)
        probe = make([]) if make is not None else None
        if probe is None:
            return None
        sl = probe._slices
        n_y = sl["y_hat"].stop - sl["y_hat"].start
        n_r = sl["residual"].stop - sl["residual"].start
        p = mon._p
        if not (n_y == n_r == len(self.y_to_topic) and p == len(self.fault_to_topic) <= 3 and n_y <= 3
                and len(probe.u) == len(self.u_map) and len(probe.y) == len(self.y_map)):
            return None
        products = []
        for name, n, scale in (("y_hat", n_y, self.y_to_topic), ("residual", n_r, self.y_to_topic),
                               ("fault_estimate", p, self.fault_to_topic),
                               ("evaluation", p, self.fault_to_topic)):
            products += [(name, i, float(scale[i])) for i in range(n)] + [(None, 0, 0.0)] * (3 - n)
        text = self.core.flat_products(n_r)
        stepper = make(products + text)
        self.core.enable_flat(stepper, len(products), n_r)
        self._vec = fastcdr.Vector3StampedPacker(self.config.plant)
        return stepper

    def output_cdr_flat(self, t_ns: int, vals: list) -> tuple[bytes, bytes, bytes, bytes]:
        """:meth:`output_cdr`'s four messages (:attr:`OUTPUT_KEYS` order) from the fast
        lane's products (the first twelve: the vectors in topic units, padded)."""
        sec, nanosec = divmod(t_ns, 1_000_000_000)
        return self._vec.pack4(sec, nanosec, vals)

    def outputs_of(self, outcome: Outcome) -> dict[str, np.ndarray] | None:
        """Topic-unit vectors of one accepted sample (estimate, residual, fault, evaluation)."""
        s = outcome.step
        if s is None:
            return None
        return {"estimate": np.asarray(s.y_hat, float) * self.y_to_topic,
                "residual": np.asarray(s.residual, float) * self.y_to_topic,
                "fault": np.asarray(s.fault_estimate, float) * self.fault_to_topic,
                "evaluation": np.asarray(s.evaluation, float) * self.fault_to_topic}


@functools.lru_cache(maxsize=64)
def _norm(type_name: str) -> str:
    parts = str(type_name).strip("/").split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    return "/".join(parts)


class ObserverNode:
    """The observer node on :mod:`fdi_monitor.runtime` (rclpy or Cyclone DDS)."""

    def __init__(self, preset: str = "dfim", node_name: str | None = None, monitor: Any | None = None,
                 fast_lane: bool = True):
        from fdi_monitor import runtime

        self.runtime = runtime
        self.msgs = runtime.messages()
        name = node_name or f"{preset}_observer"
        self.node = node = runtime.create_node(name)
        defaults = preset_parameters(preset)
        params = {}
        for key, (_, desc) in PARAMETERS.items():
            params[key] = node.declare_parameter(key, defaults[key], description=desc).value
        self.config = ObserverConfig.from_params(params)
        self.app = ObserverApp(self.config, monitor=monitor, node_name=name)
        self._buf: list[tuple] = []
        self._max_batch = int(self.config.max_batch)
        self.batches = [0, 0, 0]   # flushes, samples, largest flush
        self._warm_up()
        cfg = self.config
        qos = runtime.qos
        in_qos = qos.RELIABLE_KEEP_ALL if int(cfg.input_qos_depth) == 0 else int(cfg.input_qos_depth)
        out_qos = qos.RELIABLE_KEEP_ALL if int(cfg.output_qos_depth) == 0 else int(cfg.output_qos_depth)
        self.pub = {k: node.create_publisher(self.msgs.geometry_msgs.Vector3Stamped,
                                             getattr(cfg, k + "_topic"), out_qos)
                    for k in ("estimate", "residual", "fault", "evaluation")}
        self.diag_pub = node.create_publisher(self.msgs.diagnostic_msgs.DiagnosticArray,
                                              cfg.diagnostics_topic, out_qos)
        types = [runtime.message_class(cfg.measurement_type), runtime.message_class(cfg.input_type)]
        self.stale = dg.StaleTracker(float(cfg.stale_timeout_s))
        self._stale_published = False
        topics = [cfg.measurement_topic] + ([] if self.app.single else [cfg.input_topic])
        self._plans = [self.app.flat_plan(stream, _norm(self.app.expected_types[stream]))
                       for stream in range(len(topics))]
        for stream, topic in enumerate(topics):
            type_name = _norm(self.app.expected_types[stream])
            if type_name in FAST_TYPES:
                # raw CDR + struct decoding: 5× cheaper than the generic deserialiser, and
                # malformed bytes become a counted input problem instead of a lost sample
                node.create_subscription(types[stream], topic,
                                         lambda data, s=stream, tn=type_name: self._on_raw(s, data, tn),
                                         in_qos, raw=True)
            else:
                node.create_subscription(types[stream], topic, lambda m, s=stream: self._on_msg(s, m), in_qos)
        self._lane = None
        self.lane_samples = 0          # samples the fast lane processed (logged at exit)
        if fast_lane and len(topics) == 2 and all(self._plans):
            self._setup_lane()
        node.create_timer(float(cfg.stale_check_period_s), self._check_stale)
        self._wrong_types: set[tuple[str, str]] = set()
        self._topics = topics
        node.create_timer(1.0, self._check_graph)
        self.log = node.get_logger()
        self._logged: dict[str, int] = {}
        self.log.info(f"{name}: monitor {cfg.monitor_file}, channels {list(self.app.channels)}, "
                      f"inputs {cfg.measurement_topic} + {cfg.input_topic}")

    def _warm_up(self) -> None:
        # Compile (or load from numba's cache) the monitor's kernels before the first message
        # arrives, both the per-sample path and the batch path used for a backlog
        # (``max_batch``): otherwise the first backlog stalls the node for tens of
        # milliseconds.  The state is reset again at the first valid sample (InputGuard
        # verdict ``reset``).
        mon = self.app.monitor
        u0 = np.zeros(len(self.app.u_map))
        y0 = np.zeros(len(self.app.y_map))
        try:
            mon.reset(u0, y0)
            mon.step(0.0, u0, y0)
            mon.reset(u0, y0)
            mon.run_batch(np.array([0.0, 1e-3]), np.stack([u0, u0]), np.stack([y0, y0]))
        except Exception as exc:  # noqa: BLE001 - a warm-up failure must not hide the real one
            self.node.get_logger().warn(f"monitor warm-up failed: {exc}")

    # ------------------------------------------------------------------ fast lane
    # The common case — two messages of the fast codec paired by stamp, finite values, the
    # sample right after the last accepted one, no warning — decoded, paired and processed
    # with a fraction of the generic path's Python work (docs/nodes.md "Fast lane"): the
    # generic path makes ~240 function calls per sample (cProfile), and on a node that
    # sleeps between samples, caches are cold and that work costs ~4× its hot-loop time.
    # Anything else goes the generic way; a message is either handled here completely
    # (the same state changes and bytes as the generic path) or not touched at all.
    def _setup_lane(self) -> None:
        stepper = self.app.enable_flat()
        if stepper is None:
            return
        self._stepper = stepper
        # compile (or load from numba's cache) the lane's kernels now, not at the first
        # sample (see _warm_up); the first valid sample resets the monitor again
        mon = self.app.monitor
        try:
            stepper.step()
            mon.reset(np.zeros(len(stepper.u)), np.zeros(len(stepper.y)))
        except Exception as exc:  # noqa: BLE001 - a warm-up failure must not hide the real one
            self.node.get_logger().warn(f"fast lane warm-up failed: {exc}")
        self._readers = []
        for stream in range(2):
            (idx, scales), = self._plans[stream]
            self._readers.append(_LaneReader(_norm(self.app.expected_types[stream]), tuple(idx), scales))
        self._vec_pubs = tuple(self.pub[k] for k in ObserverApp.OUTPUT_KEYS)
        self._lane = self._lane_raw

    def _lane_raw(self, stream: int, data: bytes) -> bool:
        got = self._readers[stream].read(data)
        if got is None or self._buf:
            return False
        t_ns, vals = got
        sync = self.app.sync
        mate = sync.sole_partner(stream, t_ns)
        if mate is None:
            # the first of the pair: PairSync.add keeps it for its partner
            if not sync.store_alone(stream, t_ns, Extracted(vals)):
                return False
            self.stale.note(t_ns)
            self._stale_published = False
            return True
        core = self.app.core
        if mate.problem is not None or not core.can_offer_flat(t_ns):
            return False
        # the second of the pair: PairSync.add pairs them, _flush offers the sample
        sync.take_partner(stream, t_ns)
        self.stale.note(t_ns)
        self._stale_published = False
        b = self.batches
        b[0] += 1
        b[1] += 1
        if b[2] < 1:
            b[2] = 1
        self.lane_samples += 1
        stepper = self._stepper
        if stream == 0:
            stepper.y[:] = vals
            stepper.u[:] = mate.values
        else:
            stepper.u[:] = vals
            stepper.y[:] = mate.values
        diag, out = core.offer_flat(t_ns)
        if diag is not None:
            self.diag_pub.publish(diag)
        for pub, data in zip(self._vec_pubs, self.app.output_cdr_flat(t_ns, out)):
            pub.publish(data)
        return True

    def _on_raw(self, stream: int, data: bytes, type_name: str) -> None:
        lane = self._lane
        if lane is not None and lane(stream, data):
            return
        try:
            sec, nanosec, frame, doubles = fastcdr.decode_flat(type_name, data)
        except CdrDecodeError as exc:
            self.stale.note(None)
            self._flush()   # keep the order of events
            self._emit(self.app.malformed(stream, type_name, exc))
            return
        t_ns = sec * 1_000_000_000 + nanosec
        self.stale.note(t_ns)
        self._stale_published = False
        plan = self._plans[stream]
        samples = None if plan is None else self.app.samples_from_flat(stream, t_ns, doubles, plan)
        if samples is None:
            # the generic path (non-finite values: it words the problem; unusual fields)
            msg = fastcdr.namespace_of(type_name, sec, nanosec, frame, doubles)
            samples = self.app.samples_from(stream, msg, type_name)
        if not samples:
            return
        self._buf.extend(samples)
        # with a backlog (partners already waiting) keep collecting, then one batch
        if self.app.backlogged() and len(self._buf) < self._max_batch:
            return
        self._flush()

    def _flush(self) -> None:
        if not self._buf:
            return
        buf, self._buf = self._buf, []
        self.batches[0] += 1
        self.batches[1] += len(buf)
        self.batches[2] = max(self.batches[2], len(buf))
        for outcome in self.app.process(buf):
            self._emit(outcome)

    def _on_msg(self, stream: int, msg: Any) -> None:
        try:
            stamp = stamp_ns(msg.header.stamp)
        except Exception:  # noqa: BLE001 - counted by the app as wrong type
            stamp = None
        self.stale.note(stamp)
        self._stale_published = False
        type_name = getattr(msg, "__ros_type__", None) or _ros_type_name(msg)
        self._flush()
        for outcome in self.app.handle(stream, msg, type_name):
            self._emit(outcome)

    def _emit(self, outcome: Outcome) -> None:
        v = outcome.verdict
        if v.kind is not None:
            self._log_problem(v.kind, v.detail)
        # /diagnostics first: it is the latency-critical output (fault flags)
        if outcome.frame is not None:
            self.diag_pub.publish(outcome.diagnostics_cdr())
        msgs = self.app.output_cdr(outcome)
        if msgs is not None:
            pub = self.pub
            for key, data in msgs:
                pub[key].publish(data)

    def _log_problem(self, kind: str, detail: str) -> None:
        # Log the first occurrences of each kind and then every 1000th, so that a flood of bad
        # input does not become a flood of log lines (the counters carry the exact numbers).
        n = self._logged.get(kind, 0) + 1
        self._logged[kind] = n
        if n <= 5 or n % 1000 == 0:
            self.log.warn(f"input problem #{n} ({kind}): {detail}")

    def _check_graph(self) -> None:
        """A publisher of another type on an input topic can never be matched (DDS types
        differ), so its messages cannot even arrive: detect it in the graph and report it
        once per (topic, type) as a ``wrong_type`` input problem."""
        try:
            graph = dict(self.node.get_topic_names_and_types())
        except Exception:  # noqa: BLE001 - graph introspection is best effort
            return
        for stream, topic in enumerate(self._topics):
            want = _norm(self.app.expected_types[stream])
            for t in graph.get(topic, []):
                if _norm(t) != want and (topic, t) not in self._wrong_types:
                    self._wrong_types.add((topic, t))
                    self._flush()
                    # a live-only event (a bag holds no trace of it), reported without
                    # touching the sample counters
                    self._emit(self.app.core.note_problem(
                        "wrong_type",
                        f"a publisher of {t} on {topic} (expected {want}): its messages cannot be received"))

    def summary(self) -> str:
        c = self.app.core.guard.counts
        n, k, big = self.batches
        return (f"{c['received']} samples received, {c['accepted']} accepted, {c['rejected']} rejected; "
                f"{n} flushes (mean {k / max(n, 1):.2f} samples, largest {big})")

    def flush(self, timeout_s: float = 10.0) -> None:
        """Wait until reliable subscribers acknowledged every output (before exiting)."""
        for pub in list(self.pub.values()) + [self.diag_pub]:
            wait = getattr(pub, "wait_for_acknowledgments", None)
            if wait is not None:
                wait(timeout_s)

    def _check_stale(self) -> None:
        self._flush()   # never leave paired samples waiting for a batch that does not come
        idle = float(self.config.idle_exit_s)
        if idle > 0 and self.stale.ever_received and self.stale.silent_for() > idle:
            self.log.info(f"no input for {self.stale.silent_for():.1f} s (idle_exit_s {idle:g}): "
                          f"exiting after {self.app.core.guard.counts['received']} samples")
            self.flush()
            self.runtime.request_shutdown()
            return
        if not self.stale.is_stale():
            return
        # fresh records (current counters, last estimate) rather than the last published ones
        core = self.app.core
        base = core.compose_records(core._last_stamp if core._last_stamp is not None
                                    else self.stale.stale_stamp_ns())
        recs = dg.stale_records(base, self.stale.silent_for(), self.stale.timeout_s,
                                self.stale.ever_received)
        if not self._stale_published:
            self.log.warn(recs[0].message)
            self._stale_published = True
        self.diag_pub.publish(dg.to_cdr(recs, self.stale.stale_stamp_ns()))


def _ros_type_name(msg: Any) -> str | None:
    mod = type(msg).__module__  # rclpy classes live in <pkg>.msg._<name>
    if mod and ".msg" in mod:
        return f"{mod.split('.')[0]}/msg/{type(msg).__name__}"
    return None


def main(argv: Sequence[str] | None = None, preset: str = "dfim") -> int:
    """Console entry: ``dfim_observer`` / ``satellite_observer`` (``--ros-args`` accepted)."""
    from fdi_monitor import runtime

    runtime.init(args=list(sys.argv if argv is None else argv))
    node = None
    try:
        node = ObserverNode(preset)
        # Everything loaded so far (numpy, numba, the monitor, the middleware: ~10⁵ objects)
        # lives as long as the process: move it out of the cyclic collector's reach, so that
        # the collections triggered by the per-sample allocations stay sub-millisecond (a
        # full collection of that heap takes tens of ms, a latency spike on one sample).
        gc.collect()
        gc.freeze()
        runtime.spin(node.node)
        node._flush()
        node.flush(5.0)
        node.log.info(node.summary())
        received = node.app.core.guard.counts["received"]
        node.log.info(f"fast lane: {node.lane_samples} of {received} samples"
                      + ("" if node._lane is not None else " (not available for this configuration)"))
    except KeyboardInterrupt:
        pass
    except (runtime.RosArgsError, runtime.ParameterError, ValueError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    finally:
        runtime.shutdown()
    return 0
