"""The observer application: mapping → pairing → guard → monitor → output values.

:class:`ObserverApp` is everything between "a message arrived" and "publish these values",
without any middleware.  The live node feeds it the messages it receives; the offline
replay feeds it the columns it reads from a bag; both get the same outcomes because both
go through :meth:`ObserverApp.samples` (pairing, conversion) and the same
:class:`~fdi_monitor.pipeline.core.ObserverCore`.
"""
from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from fdi_monitor.pipeline.config import ObserverConfig, resolve_config_file
from fdi_monitor.pipeline.core import ObserverCore, Outcome
from fdi_monitor.pipeline.mapping import Extracted, StreamMapping, stamp_ns, unit_factor
from fdi_monitor.pipeline.pairing import PairSync

__all__ = ["ObserverApp", "Sample", "OUTPUT_KEYS", "normalise_type"]

OUTPUT_KEYS = ("estimate", "residual", "fault", "evaluation")
"""The vector outputs of every accepted sample (``<key>_topic`` parameters)."""


def normalise_type(type_name: str) -> str:
    """``pkg/Name`` or ``pkg/msg/Name`` → ``pkg/msg/Name``."""
    parts = str(type_name).strip("/").split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    return "/".join(parts)


class Sample(NamedTuple):
    """A paired sample for the core: stamp, values in model units, or the problem found."""

    t_ns: int | None
    u: Any
    y: Any
    problem: str | None = None
    detail: str = ""
    bad_outputs: tuple[int, ...] = ()


class ObserverApp:
    """Mapping, pairing, guard, monitor and output values of one observer.

    Parameters
    ----------
    config : ObserverConfig
    monitor : FaultMonitor, optional
        Default: loaded from the ``monitor_file`` parameter.
    node_name : str
        Status names are ``"<node_name>: <channel>"``.

    Raises
    ------
    ValueError
        The parameters do not fit the monitor (the message names the parameter).
    """

    def __init__(self, config: ObserverConfig, monitor: Any | None = None, node_name: str = "observer"):
        self.config = cfg = config
        if monitor is None:
            from fdi_monitor.monitor import load_monitor

            monitor = load_monitor(resolve_config_file(cfg.monitor_file))
        self.monitor = monitor
        self.channels = tuple(getattr(monitor, "channels", None) or monitor.observer.fault_names)
        if len(self.channels) != len(cfg.fault_units):
            raise ValueError(f"parameter `fault_units` has {len(cfg.fault_units)} entries but the "
                             f"monitor has {len(self.channels)} channels {list(self.channels)}")
        if len(cfg.measurement_fields) > 3 or len(self.channels) > 3:
            raise ValueError("the observer publishes Vector3Stamped outputs: at most 3 outputs and 3 fault "
                             f"channels (got {len(cfg.measurement_fields)} and {len(self.channels)})")
        names = list(getattr(monitor.observer, "output_names", cfg.measurement_fields))
        if len(names) != len(cfg.measurement_fields):
            names = list(cfg.measurement_fields)
        self.y_map = StreamMapping(cfg.measurement_fields, cfg.measurement_units, cfg.model_output_units,
                                   names=names)
        self.u_map = StreamMapping(cfg.input_fields, cfg.input_units, cfg.model_input_units)
        self.single = cfg.input_topic == cfg.measurement_topic
        self.topics = (cfg.measurement_topic,) if self.single else (cfg.measurement_topic, cfg.input_topic)
        self.expected_types = (normalise_type(cfg.measurement_type), normalise_type(cfg.input_type))
        jump_ns = int(round(float(cfg.time_jump_s) * 1e9))
        self.sync = PairSync(int(round(float(cfg.sync_window_s) * 1e9)), int(cfg.sync_queue), jump_ns,
                             int(cfg.resync_samples))
        fault_scale = [unit_factor(m, t) for m, t in zip(cfg.model_fault_units, cfg.fault_units)]
        self.core = ObserverCore(monitor, self.channels, float(monitor.observer.sample_time),
                                 node_name=node_name, hardware_id=cfg.plant, n_outputs=len(self.y_map),
                                 fault_scale=fault_scale, fault_units=cfg.fault_units,
                                 max_gap_samples=int(cfg.max_gap_samples), time_jump_s=float(cfg.time_jump_s),
                                 resync_samples=int(cfg.resync_samples), warn_hold_s=float(cfg.warn_hold_s),
                                 diagnostics_period_s=float(cfg.diagnostics_period_s),
                                 state_limit=float(cfg.state_limit), gap_fill=cfg.gap_fill == "interpolate",
                                 settle_s=float(cfg.settle_s), settle_max_s=float(cfg.settle_max_s))
        self.y_to_topic = 1.0 / self.y_map.scales
        self.fault_to_topic = np.asarray(fault_scale, dtype=float)

    # ------------------------------------------------------------------ input
    def mapping(self, stream: int) -> StreamMapping:
        """The field mapping of ``stream`` (0 measurement, 1 input) on a two-topic observer."""
        return self.y_map if stream == 0 else self.u_map

    def samples_from_message(self, stream: int, msg: Any, type_name: str | None = None) -> list[Sample]:
        """One received message → zero or more samples for the core (a pair completes one)."""
        want = self.expected_types[stream]
        if type_name is not None and normalise_type(type_name) != want:
            return [Sample(None, None, None, "wrong_type",
                           f"message of type {type_name} on {self.topic_of(stream)}, expected {want}")]
        try:
            t_ns = stamp_ns(msg.header.stamp)
        except (AttributeError, TypeError, ValueError):
            return [Sample(None, None, None, "malformed",
                           f"message on {self.topic_of(stream)} has no header stamp "
                           f"(type {type(msg).__name__}, expected {want})")]
        if self.single:
            return [self.combine(t_ns, self.y_map.extract(msg), self.u_map.extract(msg))]
        return self.samples(stream, t_ns, self.mapping(stream).extract(msg))

    def samples(self, stream: int, t_ns: int, extracted: Extracted) -> list[Sample]:
        """One message's mapped values (``stream``, stamp, :class:`Extracted`) → samples:
        the pairing step shared by the live node and the replay."""
        out = []
        for kind, payload in self.sync.add(stream, t_ns, extracted):
            if kind == "pair":
                y, u = payload
                out.append(self.combine(t_ns, y, u))
            elif kind in ("duplicate", "out_of_order"):
                # no stamp for the guard: a stream's own repeat must not move the pair clock
                out.append(Sample(None, None, None, kind,
                                  f"stamp {t_ns * 1e-9:.6f} s on {self.topic_of(stream)} "
                                  f"{'repeated' if kind == 'duplicate' else 'older than the previous one'}"))
            elif kind == "overload":
                out.append(Sample(None, None, None, "overload",
                                  f"message stamped {payload * 1e-9:.6f} s dropped: more than "
                                  f"{self.sync.max_pending} messages waiting for their partner"))
            else:
                out.append(Sample(None, None, None, "unpaired",
                                  f"message stamped {payload * 1e-9:.6f} s has no partner message "
                                  f"with the same stamp"))
        return out

    def malformed(self, stream: int, type_name: str, exc: Exception) -> Sample:
        """The sample of an undecodable message (same text live and in replay)."""
        return Sample(None, None, None, "malformed", f"undecodable {type_name} on {self.topic_of(stream)}: {exc}")

    def topic_of(self, stream: int) -> str:
        """The topic of ``stream`` (0 measurement, 1 input)."""
        return self.config.measurement_topic if stream == 0 else self.config.input_topic

    @staticmethod
    def combine(t_ns: int, y: Extracted, u: Extracted) -> Sample:
        """A pair's measurement and input values → one sample (the first problem found wins)."""
        for ex, is_y in ((y, True), (u, False)):
            if ex.problem is not None:
                bad = ex.bad_channels if (is_y and ex.problem == "non_finite") else ()
                return Sample(t_ns, None, None, ex.problem,
                              f"{'measurement' if is_y else 'input'}: {ex.detail}", tuple(bad))
        return Sample(t_ns, u.values, y.values)

    BACKLOG = 8

    def backlogged(self) -> bool:
        """At least :attr:`BACKLOG` messages of one topic wait for their partner: the
        executor is draining a queue, so the samples paired so far can go as one batch."""
        return not self.single and (self.sync.waiting(0) >= self.BACKLOG or self.sync.waiting(1) >= self.BACKLOG)

    # ------------------------------------------------------------------ processing
    def process(self, samples: list[Sample]) -> list[Outcome]:
        """Samples → outcomes: one through the monitor's ``step``, several through its
        batch path (:meth:`ObserverCore.process_batch`, the same numbers)."""
        if len(samples) == 1:
            return [self.core.offer(*samples[0])]
        K = len(samples)
        U = np.zeros((K, len(self.u_map)))
        Y = np.zeros((K, len(self.y_map)))
        for k, smp in enumerate(samples):
            if smp.u is not None:
                U[k] = smp.u
                Y[k] = smp.y
        return self.core.process_batch([s.t_ns for s in samples], U, Y,
                                       [(s.problem, s.detail, s.bad_outputs) for s in samples])

    # ------------------------------------------------------------------ output
    def outputs_of(self, outcome: Outcome) -> dict[str, list[float]] | None:
        """The four output vectors of an accepted sample in topic units, each padded with
        0.0 to three entries (:data:`OUTPUT_KEYS`); None for a rejected sample."""
        s = outcome.step
        if s is None:
            return None
        out = {}
        for key, vec, scale in (("estimate", s.y_hat, self.y_to_topic), ("residual", s.residual, self.y_to_topic),
                                ("fault", s.fault_estimate, self.fault_to_topic),
                                ("evaluation", s.evaluation, self.fault_to_topic)):
            v = np.asarray(vec, dtype=float)
            vals = (v * scale[:v.shape[0]]).tolist()
            out[key] = vals + [0.0] * (3 - len(vals))
        return out
