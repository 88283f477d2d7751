"""Offline deterministic replay: a recorded bag → the observer core → an output bag.

``fdi-monitor replay BAG --plant dfim [--config MONITOR] [--params-file FILE] --out OUT``

The bag is read directly (:class:`fdi_monitor.bag.BagReader`, no middleware), its input
messages are decoded, paired and checked exactly as the live observer node does
(:class:`fdi_monitor.nodes.observer_node.ObserverApp`), and the accepted samples go through
the monitor's *batch* path (``FaultMonitor.run_batch`` between re-initialisations,
:meth:`fdi_monitor.nodes.observer_core.ObserverCore.process_batch`).  The output bag holds the
same topics the live node publishes (output estimate, residual, fault estimate, evaluation,
``/diagnostics``), each message logged at its header stamp, so the same input gives the same
output bag, and a live run and its replay agree sample for sample (test_replay.py).

Messages are processed in the bag's log-time order, which is the order the recorder
received them; pairing by stamp makes the result independent of the interleaving of the
measurement and input topics anyway.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fdi_monitor.nodes import diagnostics as dg
from fdi_monitor.nodes.observer_node import (ObserverApp, ObserverConfig, PARAMETERS,
                                             preset_parameters)

__all__ = ["ReplayResult", "replay_bag", "observer_params", "decode"]


def decode(type_name: str, data: bytes) -> Any:
    """CDR bytes → a message object (raises on malformed bytes): the struct codecs of
    :mod:`fdi_monitor.nodes.fastcdr` for their types, else the DDS backend's classes."""
    from fdi_monitor.nodes import fastcdr
    from fdi_monitor.nodes.observer_node import _norm

    name = _norm(type_name)
    if name in fastcdr.FAST_TYPES:
        return fastcdr.decode(name, data)
    from fdi_monitor.runtime.dds_msgs import get_message_class

    return get_message_class(name).deserialize(bytes(data))


_TOPIC_CACHE: dict[tuple, dict[str, tuple[str, list]]] = {}


def read_topics(bag: str | Path) -> dict[str, tuple[str, list[bytes]]]:
    """All messages of a bag grouped by topic: ``{topic: (type, [cdr bytes, ...])}`` in
    recording order (per topic: the order the recorder received them).

    Uses :func:`fdi_monitor.bag.scan_mcap` (one linear pass over the chunks, also for a
    killed recording) — 4–5× faster than log-time-ordered iteration, which the replay does not
    need since it pairs streams by stamp.  The last two bags read are cached (evaluate,
    report and the live/replay comparison of the demo read the same bags).
    """
    from fdi_monitor.bag import scan_mcap
    from fdi_monitor.bag.reader import bag_files

    files, _ = bag_files(Path(bag))
    key = tuple((str(f.resolve()), f.stat().st_mtime_ns, f.stat().st_size) for f in files)
    hit = _TOPIC_CACHE.get(key)
    if hit is not None:
        return hit
    out: dict[str, tuple[str, list]] = {}
    for f in files:
        scan = scan_mcap(f)
        for r in scan.records:
            entry = out.get(r.topic)
            if entry is None:
                entry = out[r.topic] = (r.type, [])
            entry[1].append(r.data)
    while len(_TOPIC_CACHE) >= 2:
        _TOPIC_CACHE.pop(next(iter(_TOPIC_CACHE)))
    _TOPIC_CACHE[key] = out
    return out


def observer_params(preset: str, params_file: str | Path | None = None,
                    node_name: str | None = None, overrides: dict | None = None) -> dict:
    """Parameter set of an observer preset, updated from a ROS 2 parameters file (the entry
    for ``node_name``, default ``<preset>_observer``, or ``/**``) and then ``overrides``."""
    params = preset_parameters(preset)
    if params_file is not None:
        from fdi_monitor.runtime.rosargs import flatten_parameters, load_params_file, node_pattern_matches

        fq = "/" + (node_name or f"{preset}_observer")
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
    outputs: dict[str, np.ndarray]        # estimate / residual / fault / evaluation, (K, ≤3)
    detected: np.ndarray                  # (K, l) bool
    level: np.ndarray                     # (K, l) int
    threshold: np.ndarray                 # (K, l) topic units
    diagnostics: list[tuple[int, list[dg.StatusRecord]]]   # (stamp_ns, statuses) as published
    counts: dict[str, int]                # InputGuard counters
    channels: tuple[str, ...]
    out_path: Path | None = None
    topics: dict[str, str] = field(default_factory=dict)   # output key → topic


def replay_bag(bag: str | Path, out: str | Path | None = None, *, preset: str = "dfim",
               params: dict | None = None, params_file: str | Path | None = None,
               monitor_file: str | Path | None = None, monitor: Any = None,
               node_name: str | None = None, compression: str = "zstd") -> ReplayResult:
    """Replay ``bag`` through the observer core; write ``out`` (a bag directory) if given.

    Parameters
    ----------
    bag : path
        Recorded bag (directory or ``.mcap``) with the observer's input topics.
    out : path, optional
        Output bag directory (must not exist or be empty).
    preset : {"dfim", "satellite"}
        Observer preset (topic names, fields, units).
    params, params_file : optional
        Parameter overrides / a ROS 2 parameters file, as for the live node.
    monitor_file : path, optional
        Overrides the ``monitor_file`` parameter.
    monitor : FaultMonitor, optional
        An already built monitor (tests); overrides ``monitor_file``.
    node_name : str, optional
        Status names ``"<node_name>: <channel>"`` (default ``<preset>_observer``, as live).
    """
    overrides = dict(params or {})
    if monitor_file is not None:
        overrides["monitor_file"] = str(monitor_file)
    p = observer_params(preset, params_file, node_name, overrides)
    cfg = ObserverConfig.from_params(p)
    name = node_name or f"{preset}_observer"
    app = ObserverApp(cfg, monitor=monitor, node_name=name)
    data = read_topics(bag)
    streams = {cfg.measurement_topic: 0}
    if not app.single:
        streams[cfg.input_topic] = 1
    missing = [t for t in streams if t not in data]
    if missing:
        raise ValueError(f"replay: bag {bag} has no topic {', '.join(missing)} "
                         f"(topics: {sorted(data)})")
    from fdi_monitor.nodes.observer_node import _norm

    # Interleave the two streams by stamp order of arrival per stream: the pairing does not
    # depend on the interleaving (PairSync), so stream 0 then stream 1 message by message.
    queues = []
    for topic, stream in streams.items():
        type_name, items = data[topic]
        queues.append((stream, _norm(type_name), items))
    samples: list[tuple] = []
    longest = max(len(q[2]) for q in queues)
    for i in range(longest):
        for stream, type_name, items in queues:
            if i >= len(items):
                continue
            if type_name != _norm(app.expected_types[stream]):
                samples += app.samples_from(stream, None, type_name)
                continue
            try:
                msg = decode(type_name, items[i])
            except Exception as exc:  # noqa: BLE001 - counted and reported, like live
                samples.append((None, None, None, "malformed",
                                f"undecodable {type_name} on {app._topic(stream)}: {exc}", ()))
                continue   # same text as ObserverApp.malformed (the live path)
            samples += app.samples_from(stream, msg, type_name)
    n_u, n_y = len(app.u_map), len(app.y_map)
    K = len(samples)
    U = np.zeros((K, n_u))
    Y = np.zeros((K, n_y))
    t_list: list[int | None] = []
    problems = []
    for k, (t_ns, u, y, problem, detail, bad) in enumerate(samples):
        t_list.append(t_ns)
        if u is not None:
            U[k] = u
            Y[k] = y
        problems.append((problem, detail, bad))
    outcomes = app.core.process_batch(t_list, U, Y, problems)
    return _collect(app, outcomes, out, compression, name)


def _collect(app: ObserverApp, outcomes, out, compression: str, name: str) -> ReplayResult:
    cfg = app.config
    keys = ("estimate", "residual", "fault", "evaluation")
    rows: dict[str, list] = {k: [] for k in keys}
    t_acc, det, lev, thr = [], [], [], []
    diags: list[tuple[int, list[dg.StatusRecord]]] = []
    for i, oc in enumerate(outcomes):
        vals = app.outputs_of(oc)
        if vals is not None:
            t_acc.append(oc.stamp_ns)
            for k in keys:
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
        topics={k: getattr(cfg, k + "_topic") for k in keys} | {"diagnostics": cfg.diagnostics_topic})
    if out is not None:
        res.out_path = write_output_bag(out, app, outcomes, compression)
    return res


def write_output_bag(out: str | Path, app: ObserverApp, outcomes, compression: str = "zstd") -> Path:
    """Write what the live node would have published, each message logged at its stamp."""
    from fdi_monitor.bag import BagWriter
    from fdi_monitor.bag.qos import qos_from_runtime
    from fdi_monitor.runtime import dds_msgs, qos as rqos

    msgs = dds_msgs.packages()
    cfg = app.config
    offered = [qos_from_runtime(rqos.RELIABLE_KEEP_ALL if int(cfg.output_qos_depth) == 0
                                else rqos.QoSProfile(depth=int(cfg.output_qos_depth)))]
    w = BagWriter(out, compression=compression,
                  custom_data={"fdi_monitor.replay": "offline batch replay of the observer core"})
    vec = msgs.geometry_msgs.Vector3Stamped
    ch = {k: w.add_topic(getattr(cfg, k + "_topic"), vec, offered)
          for k in ("estimate", "residual", "fault", "evaluation")}
    ch_diag = w.add_topic(cfg.diagnostics_topic, msgs.diagnostic_msgs.DiagnosticArray, offered)
    for oc in outcomes:
        encoded = app.output_cdr(oc)
        if encoded is not None:
            for k, data in encoded:
                w.write(ch[k], oc.stamp_ns, data)
        if oc.frame is not None:
            w.write(ch_diag, oc.stamp_ns, oc.diagnostics_cdr())
    w.close()
    return Path(out)


def read_observer_outputs(bag: str | Path, preset: str = "dfim", params: dict | None = None
                          ) -> dict[str, Any]:
    """Observer outputs recorded in a bag (live or replay): per output key the stamps (ns)
    and values (K, 3), and the ``/diagnostics`` statuses (stamp, records)."""
    p = preset_parameters(preset)
    p.update(params or {})
    topics = {p[k + "_topic"]: k for k in ("estimate", "residual", "fault", "evaluation")}
    diag_topic = p["diagnostics_topic"]
    data: dict[str, list] = {k: [] for k in topics.values()}
    stamps: dict[str, list] = {k: [] for k in topics.values()}
    diags = []
    bagdata = read_topics(bag)
    for topic, (type_name, items) in bagdata.items():
        if topic == diag_topic:
            diags = [dg.from_msg(decode(type_name, d)) for d in items]
        elif topic in topics:
            k = topics[topic]
            for d in items:
                msg = decode(type_name, d)
                stamps[k].append(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)
                data[k].append((msg.vector.x, msg.vector.y, msg.vector.z))
    out: dict[str, Any] = {k: (np.array(stamps[k], dtype=np.int64), np.array(data[k]).reshape(-1, 3))
                           for k in data}
    out["diagnostics"] = diags
    return out


__all__ += ["write_output_bag", "read_observer_outputs"]


def compare_outputs(live_bag: str | Path, replay_out: str | Path, preset: str = "dfim") -> dict:
    """Compare the observer outputs of a live recording with a replay's output bag.

    Returns ``{"samples_live", "samples_replay", "samples_compared", "max_abs_diff" (per output
    key), "diagnostics_live", "diagnostics_replay", "diagnostics_identical", "identical"}``;
    STALE statuses (published live on silence only) are left out of the comparison.
    """
    a = read_observer_outputs(live_bag, preset)
    b = read_observer_outputs(replay_out, preset)
    out: dict[str, Any] = {"max_abs_diff": {}}
    same_stamps = True
    for key in ("estimate", "residual", "fault", "evaluation"):
        ta, va = a[key]
        tb, vb = b[key]
        out["samples_live"], out["samples_replay"] = int(ta.size), int(tb.size)
        if ta.size != tb.size or not np.array_equal(ta, tb):
            same_stamps = False
            common, ia, ib = np.intersect1d(ta, tb, return_indices=True)
            va, vb = va[ia], vb[ib]
        out["samples_compared"] = int(va.shape[0])
        out["max_abs_diff"][key] = float(np.max(np.abs(va - vb))) if va.size else 0.0

    def nonstale(diags):
        return [(st, [(r.name, r.level, r.message, r.values) for r in recs]) for st, recs in diags
                if not any(r.level == dg.STALE for r in recs)]
    da, db = nonstale(a["diagnostics"]), nonstale(b["diagnostics"])
    out["diagnostics_live"], out["diagnostics_replay"] = len(da), len(db)
    out["diagnostics_identical"] = da == db
    out["same_stamps"] = same_stamps
    out["identical"] = bool(same_stamps and out["diagnostics_identical"]
                            and all(v == 0.0 for v in out["max_abs_diff"].values()))
    return out


__all__ += ["compare_outputs"]
