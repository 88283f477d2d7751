"""Offline deterministic replay: a recorded bag → the observer pipeline → an output bag.

``fdi-monitor replay BAG --plant dfim [--config MONITOR] [--params-file FILE] --out OUT``

The bag is read directly (no middleware): each input topic is decoded to columns (stamps,
log times, the mapped fields; :func:`read_columns`), the messages are paired and checked
in the order the recorder received them by the same :class:`~fdi_monitor.pipeline.ObserverApp`
the live node uses, and the accepted samples go through the monitor's *batch* path
(:meth:`~fdi_monitor.pipeline.ObserverCore.process_batch`).  The output bag holds the topics
the live node publishes (output estimate, residual, fault estimate, evaluation,
``/diagnostics``), each message logged at its header stamp, so a live run and its replay
agree sample for sample (test_replay.py, the demo).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from fdi_monitor.pipeline import (OUTPUT_KEYS, ObserverApp, ObserverConfig, PARAMETERS, Sample,
                                  normalise_type, preset_parameters)
from fdi_monitor.pipeline.mapping import Extracted, FieldError, compile_path
from fdi_monitor.pipeline.status import STALE, StatusRecord, from_msg, to_msg

__all__ = ["TopicColumns", "read_columns", "ReplayResult", "replay_bag", "observer_params",
           "write_output_bag", "read_observer_outputs", "compare_outputs", "decode"]

_VEC_FIELDS = ("vector.x", "vector.y", "vector.z")


def decode(type_name: str, data: bytes) -> Any:
    """CDR bytes → a message of the DDS backend's classes (raises on undecodable bytes)."""
    from fdi_monitor.runtime.dds_msgs import get_message_class

    return get_message_class(normalise_type(type_name)).deserialize(bytes(data))


@dataclass
class TopicColumns:
    """One topic of a bag as columns.

    ``stamp_ns`` (K,) header stamps, ``log_time_ns`` (K,) receive times, ``values``
    (K, n_fields) the requested fields (NaN where a message could not be read);
    ``type`` the topic's message type; ``errors`` row → ``(kind, detail)`` for the
    messages that could not be read (``malformed``: undecodable; ``missing_field``,
    ``wrong_length``, ``not_a_number``: a field)."""

    stamp_ns: np.ndarray
    log_time_ns: np.ndarray
    values: np.ndarray
    type: str = ""
    errors: dict[int, tuple[str, str]] = field(default_factory=dict)


def read_columns(bag: str | Path, topic: str, fields: Sequence[str]) -> TopicColumns:
    """Decode every message of ``topic`` to columns (see :class:`TopicColumns`).

    Per message with the DDS backend's message classes; the one place the replay decodes
    input topics, so a faster column reader can replace it.

    Raises
    ------
    ValueError
        The bag has no topic ``topic`` (the message lists its topics).
    """
    from fdi_monitor.bag import BagReader

    reader = BagReader(bag)
    if topic not in reader.topics:
        raise ValueError(f"replay: bag {bag} has no topic {topic} (topics: {sorted(reader.topics)})")
    type_name = normalise_type(reader.topics[topic].type)
    getters = [compile_path(f) for f in fields]
    stamps, logs, rows = [], [], []
    errors: dict[int, tuple[str, str]] = {}
    nan_row = [float("nan")] * len(getters)
    for i, rec in enumerate(reader.records([topic])):
        logs.append(rec.log_time)
        try:
            msg = decode(type_name, rec.data)
            stamp = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
        except Exception as exc:  # noqa: BLE001 - counted and reported, like live
            stamps.append(0)
            rows.append(nan_row)
            errors[i] = ("malformed", f"undecodable {type_name} on {topic}: {exc}")
            continue
        stamps.append(stamp)
        try:
            rows.append([float(g(msg)) for g in getters])
        except FieldError as exc:
            rows.append(nan_row)
            errors[i] = ("wrong_length" if "out of range" in str(exc) else "missing_field", str(exc))
        except (TypeError, ValueError):
            rows.append(nan_row)
            errors[i] = ("not_a_number", "a mapped field is not a number")
    return TopicColumns(np.array(stamps, dtype=np.int64), np.array(logs, dtype=np.int64),
                        np.array(rows, dtype=float).reshape(len(rows), len(getters)), type_name, errors)


def observer_params(preset: str | None, params_file: str | Path | None = None,
                    node_name: str | None = None, overrides: dict | None = None) -> dict:
    """Parameters of an observer: the plant's preset, updated from a ROS 2 parameters file
    (the entry for ``node_name``, default ``<preset>_observer``, or ``/**``), then ``overrides``."""
    params = preset_parameters(preset)
    if params_file is not None:
        from fdi_monitor.runtime.rosargs import flatten_parameters, load_params_file, node_pattern_matches

        fq = "/" + (node_name or (f"{preset}_observer" if preset else "observer"))
        for key, values in load_params_file(params_file):
            if node_pattern_matches(key, fq):
                flat = flatten_parameters(values) if isinstance(values, dict) else {}
                params.update({k: v for k, v in flat.items() if k in PARAMETERS})
    params.update(overrides or {})
    return params


@dataclass
class ReplayResult:
    """What a replay computed (arrays over the *accepted* samples unless noted)."""

    t_ns: np.ndarray                      # (K,) stamps of accepted samples
    outputs: dict[str, np.ndarray]        # estimate / residual / fault / evaluation, (K, 3)
    detected: np.ndarray                  # (K, l) bool
    level: np.ndarray                     # (K, l) int
    threshold: np.ndarray                 # (K, l) topic units
    diagnostics: list[tuple[int, list[StatusRecord]]]   # (stamp_ns, statuses) as published
    counts: dict[str, int]                # InputGuard counters
    channels: tuple[str, ...]
    out_path: Path | None = None
    topics: dict[str, str] = field(default_factory=dict)   # output key → topic


def _samples_of_bag(app: ObserverApp, bag: str | Path) -> list[Sample]:
    """Every input message of ``bag`` through the app's pairing, in log-time order."""
    cfg = app.config
    if app.single:
        plan = [(0, cfg.measurement_topic, tuple(app.y_map.fields) + tuple(app.u_map.fields))]
    else:
        plan = [(0, cfg.measurement_topic, app.y_map.fields), (1, cfg.input_topic, app.u_map.fields)]
    cols = [(stream, read_columns(bag, topic, fields)) for stream, topic, fields in plan]
    order = np.concatenate([np.stack([c.log_time_ns, np.full(c.log_time_ns.size, s),
                                      np.arange(c.log_time_ns.size)], axis=1) for s, c in cols])
    order = order[np.lexsort((order[:, 1], order[:, 0]))] if order.size else order.reshape(0, 3)
    by_stream = dict(cols)
    n_y = len(app.y_map)
    samples: list[Sample] = []
    for _, stream, i in order.tolist():
        c = by_stream[stream]
        want = app.expected_types[stream]
        if c.type != want:
            samples.append(Sample(None, None, None, "wrong_type",
                                  f"message of type {c.type} on {app.topic_of(stream)}, expected {want}"))
            continue
        err = c.errors.get(i)
        if err is not None and err[0] == "malformed":
            samples.append(Sample(None, None, None, *err))
            continue
        t_ns, row = int(c.stamp_ns[i]), c.values[i]
        if app.single:
            y, u = ((Extracted(None, *err),) * 2 if err is not None else
                    (app.y_map.convert(row[:n_y]), app.u_map.convert(row[n_y:])))
            samples.append(app.combine(t_ns, y, u))
        else:
            ex = Extracted(None, *err) if err is not None else app.mapping(stream).convert(row)
            samples += app.samples(stream, t_ns, ex)
    return samples


def replay_bag(bag: str | Path, out: str | Path | None = None, *, preset: str | None = None,
               params: dict | None = None, params_file: str | Path | None = None,
               monitor_file: str | Path | None = None, monitor: Any = None,
               node_name: str | None = None, compression: str = "zstd",
               progress: Callable[[str], None] | None = None) -> ReplayResult:
    """Replay ``bag`` through the observer pipeline; write ``out`` (a bag directory) if given.

    Parameters
    ----------
    bag : path
        Recorded bag (directory or ``.mcap``) with the observer's input topics.
    out : path, optional
        Output bag directory (must not exist or be empty).
    preset : str, optional
        Registered plant whose observer preset gives the topics, fields and units (None:
        the generic defaults, then ``params``).
    params, params_file : optional
        Parameter overrides / a ROS 2 parameters file, as for the live node.
    monitor_file : path, optional
        Overrides the ``monitor_file`` parameter.
    monitor : FaultMonitor, optional
        An already built monitor (tests); overrides ``monitor_file``.
    node_name : str, optional
        Status names ``"<node_name>: <channel>"`` (default as the live node's).
    progress : callable, optional
        Called with one line per stage (decoded, monitored) and about every 5 s while the
        output bag is written: a long replay is never silent.

    Raises
    ------
    ValueError
        The bag lacks an input topic, or a parameter is invalid.
    """
    overrides = dict(params or {})
    if monitor_file is not None:
        overrides["monitor_file"] = str(monitor_file)
    cfg = ObserverConfig.from_params(observer_params(preset, params_file, node_name, overrides))
    name = node_name or (f"{preset}_observer" if preset else "observer")
    app = ObserverApp(cfg, monitor=monitor, node_name=name)
    say = progress or (lambda line: None)
    t0 = time.monotonic()
    samples = _samples_of_bag(app, bag)
    say(f"decoded {len(samples)} input samples in {time.monotonic() - t0:.1f} s")
    U = np.zeros((len(samples), len(app.u_map)))
    Y = np.zeros((len(samples), len(app.y_map)))
    for k, s in enumerate(samples):
        if s.u is not None:
            U[k] = s.u
            Y[k] = s.y
    t1 = time.monotonic()
    outcomes = app.core.process_batch([s.t_ns for s in samples], U, Y,
                                      [(s.problem, s.detail, s.bad_outputs) for s in samples])
    say(f"monitored {len(samples)} samples in {time.monotonic() - t1:.1f} s")
    return _collect(app, outcomes, out, compression, say)


def _collect(app: ObserverApp, outcomes, out, compression: str,
             say: Callable[[str], None] = lambda line: None) -> ReplayResult:
    cfg = app.config
    rows: dict[str, list] = {k: [] for k in OUTPUT_KEYS}
    t_acc, det, lev, thr = [], [], [], []
    diags: list[tuple[int, list[StatusRecord]]] = []
    for oc in outcomes:
        vals = app.outputs_of(oc)
        if vals is not None:
            t_acc.append(oc.stamp_ns)
            for k in OUTPUT_KEYS:
                rows[k].append(vals[k])
            det.append(np.asarray(oc.step.detected, bool))
            lev.append(np.asarray(oc.step.level, int))
            thr.append(np.asarray(oc.step.threshold, float) * app.fault_to_topic)
        if oc.statuses is not None:
            diags.append((oc.stamp_ns, oc.statuses))
    nl = len(app.channels)
    res = ReplayResult(
        t_ns=np.array(t_acc, dtype=np.int64),
        outputs={k: (np.array(v) if v else np.zeros((0, 3))) for k, v in rows.items()},
        detected=np.array(det) if det else np.zeros((0, nl), bool),
        level=np.array(lev) if lev else np.zeros((0, nl), int),
        threshold=np.array(thr) if thr else np.zeros((0, nl)),
        diagnostics=diags, counts=dict(app.core.guard.counts), channels=app.channels,
        topics={k: getattr(cfg, k + "_topic") for k in OUTPUT_KEYS} | {"diagnostics": cfg.diagnostics_topic})
    if out is not None:
        res.out_path = write_output_bag(out, app, outcomes, compression, say)
    return res


def write_output_bag(out: str | Path, app: ObserverApp, outcomes, compression: str = "zstd",
                     say: Callable[[str], None] = lambda line: None) -> Path:
    """Write what the live node would have published, each message logged at its stamp,
    encoded by the DDS backend's message classes."""
    from fdi_monitor.bag import BagWriter
    from fdi_monitor.bag.qos import qos_from_runtime
    from fdi_monitor.runtime import dds_msgs, qos as rqos

    msgs = dds_msgs.packages()
    cfg = app.config
    offered = [qos_from_runtime(rqos.RELIABLE_KEEP_ALL if int(cfg.output_qos_depth) == 0
                                else rqos.QoSProfile(depth=int(cfg.output_qos_depth)))]
    w = BagWriter(out, compression=compression,
                  custom_data={"fdi_monitor.replay": "offline batch replay of the observer pipeline"})
    vec = msgs.geometry_msgs.Vector3Stamped
    ch = {k: w.add_topic(getattr(cfg, k + "_topic"), vec, offered) for k in OUTPUT_KEYS}
    ch_diag = w.add_topic(cfg.diagnostics_topic, msgs.diagnostic_msgs.DiagnosticArray, offered)
    t_last = t0 = time.monotonic()
    for i, oc in enumerate(outcomes):
        if time.monotonic() - t_last >= 5.0:
            t_last = time.monotonic()
            say(f"writing the output bag: {i} of {len(outcomes)} samples "
                f"({i / max(t_last - t0, 1e-9):.0f} samples/s)")
        if oc.statuses is not None:
            w.write(ch_diag, oc.stamp_ns, to_msg(oc.statuses, oc.stamp_ns, msgs).serialize())
        values = app.outputs_of(oc)
        if values is not None:
            sec, nanosec = divmod(oc.stamp_ns, 1_000_000_000)
            for k, (x, y, z) in values.items():
                m = vec()
                m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id = sec, nanosec, cfg.plant
                m.vector.x, m.vector.y, m.vector.z = x, y, z
                w.write(ch[k], oc.stamp_ns, m.serialize())
    w.close()
    return Path(out)


def read_observer_outputs(bag: str | Path, preset: str | None = None, params: dict | None = None
                          ) -> dict[str, Any]:
    """Observer outputs recorded in a bag (live or replay): per output key the stamps (ns)
    and values (K, 3), and the ``/diagnostics`` statuses ``(stamp, records)``."""
    from fdi_monitor.bag import BagReader

    p = preset_parameters(preset)
    p.update(params or {})
    reader = BagReader(bag)
    out: dict[str, Any] = {}
    for key in OUTPUT_KEYS:
        topic = p[key + "_topic"]
        if topic in reader.topics:
            c = read_columns(bag, topic, _VEC_FIELDS)
            out[key] = (c.stamp_ns, c.values)
        else:
            out[key] = (np.zeros(0, np.int64), np.zeros((0, 3)))
    diag_topic = p["diagnostics_topic"]
    out["diagnostics"] = [from_msg(decode(r.type, r.data)) for r in reader.records([diag_topic])] \
        if diag_topic in reader.topics else []
    return out


def _sample_statuses(diags) -> list:
    """The statuses that describe samples: without the STALE and the timer reports (those
    depend on the node clock, which a replay does not have)."""
    return [(st, [(r.name, r.level, r.message, r.values) for r in recs]) for st, recs in diags
            if not any(r.level == STALE or ("report", "timer") in r.values for r in recs)]


def compare_outputs(live_bag: str | Path, replay_out: str | Path, preset: str | None = None) -> dict:
    """Compare the observer outputs of a live recording with a replay's output bag, decoded.

    Returns ``{"samples_live", "samples_replay", "samples_compared", "max_abs_diff" (per
    output key), "diagnostics_live", "diagnostics_replay", "diagnostics_identical",
    "same_stamps", "identical"}``; STALE and timer statuses are left out.
    """
    a = read_observer_outputs(live_bag, preset)
    b = read_observer_outputs(replay_out, preset)
    out: dict[str, Any] = {"max_abs_diff": {}}
    same_stamps = True
    for key in OUTPUT_KEYS:
        ta, va = a[key]
        tb, vb = b[key]
        out["samples_live"], out["samples_replay"] = int(ta.size), int(tb.size)
        if ta.size != tb.size or not np.array_equal(ta, tb):
            same_stamps = False
            _, ia, ib = np.intersect1d(ta, tb, return_indices=True)
            va, vb = va[ia], vb[ib]
        out["samples_compared"] = int(va.shape[0])
        out["max_abs_diff"][key] = float(np.max(np.abs(va - vb))) if va.size else 0.0
    da, db = _sample_statuses(a["diagnostics"]), _sample_statuses(b["diagnostics"])
    out["diagnostics_live"], out["diagnostics_replay"] = len(da), len(db)
    out["diagnostics_identical"] = da == db
    out["same_stamps"] = same_stamps
    out["identical"] = bool(same_stamps and out["diagnostics_identical"]
                            and all(v == 0.0 for v in out["max_abs_diff"].values()))
    return out
