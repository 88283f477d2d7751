"""The generic observer node: one fault monitor (CONTRACTS.md "Monitor") on ROS topics.

Configured entirely by parameters (``PARAMETERS``; ``dfim_observer`` and
``satellite_observer`` are the presets in :data:`PRESETS`):

* inputs — a *measurement* topic (outputs ``y``) and an *input* topic (``u``), each with a
  message type, one field path per vector entry and the topic-side unit of each entry;
  the model-side units convert them (rad/s on topics ↔ rpm in the DFIM model).  When both
  are the same topic, one message carries ``(u, y)``; otherwise messages are paired by
  exact header stamp (:class:`PairSync`).
* outputs — per accepted sample, ``geometry_msgs/Vector3Stamped`` messages of the output
  estimate ``ŷ``, the residual, the fault estimate (``MonitorStep.fault_signal``) and the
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

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from fdi_monitor.nodes import diagnostics as dg
from fdi_monitor.nodes.io_mapping import StreamMapping, sec_to_stamp, stamp_ns, unit_factor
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
    "fault_topic": ("/dfim/observer/fault_estimate", "Fault estimate (MonitorStep.fault_signal, Vector3Stamped, topic units)."),
    "evaluation_topic": ("/dfim/observer/evaluation", "Evaluated residual compared with the thresholds (Vector3Stamped, topic units)."),
    "diagnostics_topic": ("/diagnostics", "diagnostic_msgs/DiagnosticArray output."),
    "stale_timeout_s": (1.0, "Input silence (node clock) after which every channel is STALE."),
    "stale_check_period_s": (0.2, "How often the silence is checked (node clock)."),
    "max_gap_samples": (50, "A gap of more missing samples re-initialises observer and evaluation from the next valid sample."),
    "warn_hold_s": (1.0, "How long (stamp time) a channel stays at least WARN after an input problem."),
    "diagnostics_period_s": (0.1, "Diagnostics publication period in stamp time (also published at once on any change)."),
    "sync_queue": (200, "Unpaired messages kept while pairing measurement and input by stamp."),
    "input_qos_depth": (0, "Input subscription history: 0 = reliable keep-all (loss-free), N = reliable keep-last N."),
    "output_qos_depth": (1000, "History depth of the output publishers (reliable keep-last)."),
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
    """Pair two streams by exact stamp (measurement, input), in arrival order.

    A message waits for its partner for at most ``queue`` other unpaired messages of its
    stream; an evicted message is reported (``unpaired``), never silently dropped.
    """

    def __init__(self, queue: int):
        self.queue = max(1, int(queue))
        self._pending: list[dict[int, Any]] = [{}, {}]

    def add(self, stream: int, t_ns: int, item: Any) -> tuple[Any, Any] | None | list:
        other = 1 - stream
        if t_ns in self._pending[other]:
            mate = self._pending[other].pop(t_ns)
            return (item, mate) if stream == 0 else (mate, item)
        mine = self._pending[stream]
        if t_ns in mine:  # duplicate stamp on one stream: keep the first, report the second
            return ["duplicate"]
        mine[t_ns] = item
        evicted = []
        while len(mine) > self.queue:
            old = next(iter(mine))
            mine.pop(old)
            evicted.append(old)
        return evicted or None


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
        res = self.sync.add(stream, t_ns, ex)
        if res is None:
            return []
        if isinstance(res, list):
            if res == ["duplicate"]:
                return [(t_ns, None, None, "duplicate",
                         f"duplicate stamp {t_ns * 1e-9:.6f} s on {self._topic(stream)}", ())]
            return [(None, None, None, "unpaired",
                     f"message stamped {old * 1e-9:.6f} s on {self._topic(stream)} never got its "
                     f"partner on {self._topic(1 - stream)}", ()) for old in res]
        y, u = res
        return [self._combine(t_ns, y, u)]

    def _topic(self, stream: int) -> str:
        return self.config.measurement_topic if stream == 0 else self.config.input_topic

    def _combine(self, t_ns, y, u) -> tuple:
        for ex, is_y in ((y, True), (u, False)):
            if ex.problem is not None:
                bad = ex.bad_channels if (is_y and ex.problem == "non_finite") else ()
                where = "measurement" if is_y else "input"
                return (t_ns, None, None, ex.problem, f"{where}: {ex.detail}", bad)
        return (t_ns, u.values, y.values, None, "", ())

    def handle(self, stream: int, msg: Any, type_name: str | None = None) -> list[Outcome]:
        """Live path: every sample goes through ``ObserverCore.offer`` (monitor ``step``)."""
        out = []
        for t_ns, u, y, problem, detail, bad in self.samples_from(stream, msg, type_name):
            out.append(self.core.offer(t_ns, u, y, problem, detail, bad))
        return out

    def outputs_of(self, outcome: Outcome) -> dict[str, np.ndarray] | None:
        """Topic-unit vectors of one accepted sample (estimate, residual, fault, evaluation)."""
        s = outcome.step
        if s is None:
            return None
        return {"estimate": np.asarray(s.y_hat, float) * self.y_to_topic,
                "residual": np.asarray(s.residual, float) * self.y_to_topic,
                "fault": np.asarray(s.fault_signal, float) * self.fault_to_topic,
                "evaluation": np.asarray(s.evaluation, float) * self.fault_to_topic}


def _norm(type_name: str) -> str:
    parts = str(type_name).strip("/").split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    return "/".join(parts)


def _vec3(msgs: Any, t_ns: int, values: np.ndarray, frame: str) -> Any:
    m = msgs.geometry_msgs.Vector3Stamped()
    m.header.stamp.sec, m.header.stamp.nanosec = t_ns // 1_000_000_000, t_ns % 1_000_000_000
    m.header.frame_id = frame
    v = [float(x) for x in values] + [0.0] * (3 - len(values))
    m.vector.x, m.vector.y, m.vector.z = v[0], v[1], v[2]
    return m


class ObserverNode:
    """The observer node on :mod:`fdi_monitor.runtime` (rclpy or Cyclone DDS)."""

    def __init__(self, preset: str = "dfim", node_name: str | None = None, monitor: Any | None = None):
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
        cfg = self.config
        qos = runtime.qos
        in_qos = qos.RELIABLE_KEEP_ALL if int(cfg.input_qos_depth) == 0 else int(cfg.input_qos_depth)
        out_qos = int(cfg.output_qos_depth) or qos.DEFAULT
        self.pub = {k: node.create_publisher(self.msgs.geometry_msgs.Vector3Stamped,
                                             getattr(cfg, k + "_topic"), out_qos)
                    for k in ("estimate", "residual", "fault", "evaluation")}
        self.diag_pub = node.create_publisher(self.msgs.diagnostic_msgs.DiagnosticArray,
                                              cfg.diagnostics_topic, out_qos)
        types = [runtime.message_class(cfg.measurement_type), runtime.message_class(cfg.input_type)]
        self.stale = dg.StaleTracker(float(cfg.stale_timeout_s))
        self._stale_published = False
        node.create_subscription(types[0], cfg.measurement_topic,
                                 lambda m: self._on_msg(0, m), in_qos)
        if not self.app.single:
            node.create_subscription(types[1], cfg.input_topic, lambda m: self._on_msg(1, m), in_qos)
        node.create_timer(float(cfg.stale_check_period_s), self._check_stale)
        self.log = node.get_logger()
        self._logged: dict[str, int] = {}
        self.log.info(f"{name}: monitor {cfg.monitor_file}, channels {list(self.app.channels)}, "
                      f"inputs {cfg.measurement_topic} + {cfg.input_topic}")

    def _on_msg(self, stream: int, msg: Any) -> None:
        try:
            stamp = stamp_ns(msg.header.stamp)
        except Exception:  # noqa: BLE001 - counted by the app as wrong type
            stamp = None
        self.stale.note(stamp)
        self._stale_published = False
        type_name = getattr(msg, "__ros_type__", None) or _ros_type_name(msg)
        for outcome in self.app.handle(stream, msg, type_name):
            self._emit(outcome)

    def _emit(self, outcome: Outcome) -> None:
        v = outcome.verdict
        if v.kind is not None and v.kind not in ("gap",):
            self._log_problem(v.kind, v.detail)
        elif v.kind == "gap":
            self._log_problem("gap", v.detail)
        vals = self.app.outputs_of(outcome)
        if vals is not None:
            frame = self.config.plant
            for key, arr in vals.items():
                self.pub[key].publish(_vec3(self.msgs, outcome.stamp_ns, arr, frame))
        if outcome.statuses is not None:
            st = outcome.stamp_ns
            self.diag_pub.publish(dg.to_msg(outcome.statuses, (st // 1_000_000_000, st % 1_000_000_000),
                                            self.msgs))

    def _log_problem(self, kind: str, detail: str) -> None:
        # Log the first occurrences of each kind and then every 1000th, so that a flood of bad
        # input does not become a flood of log lines (the counters carry the exact numbers).
        n = self._logged.get(kind, 0) + 1
        self._logged[kind] = n
        if n <= 5 or n % 1000 == 0:
            self.log.warn(f"input problem #{n} ({kind}): {detail}")

    def _check_stale(self) -> None:
        if not self.stale.is_stale():
            return
        base = self.app.core.last_statuses or self.app.core._compose(self.stale.stale_stamp_ns())
        recs = dg.stale_records(base, self.stale.silent_for(), self.stale.timeout_s,
                                self.stale.ever_received)
        if not self._stale_published:
            self.log.warn(recs[0].message)
            self._stale_published = True
        self.diag_pub.publish(dg.to_msg(recs, sec_to_stamp(self.stale.stale_stamp_ns() * 1e-9),
                                        self.msgs))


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
        runtime.spin(node.node)
    except KeyboardInterrupt:
        pass
    finally:
        runtime.shutdown()
    return 0
