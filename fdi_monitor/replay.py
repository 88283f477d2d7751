"""Offline deterministic replay: a recorded bag → the observer pipeline → an output bag.

``fdi-monitor replay BAG --plant dfim [--config MONITOR] [--params-file FILE] --out OUT``

The bag is read directly (no middleware) and in columns: the input topics are decoded in
one pass by the bag layer's column reader (:func:`fdi_monitor.bag.read_topic_columns`:
stamps, log times, the mapped fields), the messages are paired and checked in the order
the recorder received them with the semantics of the
:class:`~fdi_monitor.pipeline.ObserverApp` the live node uses, and all samples go through
the observer core's batch path at once
(:meth:`~fdi_monitor.pipeline.ObserverCore.process_columns`: the guard, the monitor's
``run_batch`` and the status bookkeeping of the live node, in columns).  The output bag
holds the topics the live node publishes (output estimate, residual, fault estimate,
evaluation, ``/diagnostics``), each message logged at its header stamp and encoded column
by column (:func:`fdi_monitor.bag.encode_columns`), so a live run and its replay agree
sample for sample (test_replay.py, the demo).

Messages the column reader cannot decode are handed, with their bytes, to the DDS
backend's message class the live node decodes with: what it refuses is a ``malformed``
sample with the live node's text, what it accepts goes on as the live node's message.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from fdi_monitor.pipeline import (OUTPUT_KEYS, ObserverApp, ObserverConfig, PARAMETERS, Sample,
                                  preset_parameters)
from fdi_monitor.pipeline.app import normalise_type
from fdi_monitor.pipeline.status import (MIDDLEWARE_DROPPED_KEY, OVERLOAD_DROPPED_KEY, STALE, StatusRecord, from_msg,
                                         to_msg)

__all__ = ["ReplayResult", "ReplayInputs", "read_inputs", "replay_bag", "observer_params",
           "write_output_bag", "read_observer_outputs", "compare_outputs", "decode"]

_VEC_TYPE = "geometry_msgs/msg/Vector3Stamped"
_VEC_FIELDS = ("vector.x", "vector.y", "vector.z")


def decode(type_name: str, data: bytes) -> Any:
    """CDR bytes → a message of the DDS backend's classes (raises on undecodable bytes)."""
    from fdi_monitor.runtime.dds_msgs import get_message_class

    return get_message_class(normalise_type(type_name)).deserialize(bytes(data))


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
class ReplayInputs:
    """The samples of a bag for the observer core, in columns (see :func:`read_inputs`).

    ``t_ns`` (K,) stamps, ``has_stamp`` (K,) whether a sample has one, ``U`` (K, m) and
    ``Y`` (K, p) values in model units, ``problems`` sample index → ``(kind, detail,
    bad_outputs)`` for the samples with a problem (as :class:`~fdi_monitor.pipeline.Sample`);
    ``vectorised`` whether the pairing was judged in bulk (else message by message)."""

    t_ns: np.ndarray
    has_stamp: np.ndarray
    U: np.ndarray
    Y: np.ndarray
    problems: dict[int, tuple[str, str, tuple[int, ...]]]
    vectorised: bool = True

    def __len__(self) -> int:
        return len(self.t_ns)


@dataclass
class _Stream:
    """One input topic of the bag: the columns of its messages and what became of the ones
    the column reader could not decode."""

    stream: int
    log_ns: np.ndarray
    stamp_ns: np.ndarray
    values: np.ndarray
    malformed: dict[int, Sample]          # row → the live node's malformed sample
    decoded: dict[int, Any]               # row → message decoded by the backend instead
    wrong_type: Sample | None = None      # every message: a wrong type on the topic


def _read_streams(app: ObserverApp, bag: str | Path) -> list[_Stream]:
    from fdi_monitor.bag import BagReader, read_topic_columns

    cfg = app.config
    if app.single:
        plan = [(0, cfg.measurement_topic, tuple(app.y_map.fields) + tuple(app.u_map.fields))]
    else:
        plan = [(0, cfg.measurement_topic, app.y_map.fields), (1, cfg.input_topic, app.u_map.fields)]
    reader = BagReader(bag)
    topics = reader.topics
    wanted, wrong, by_message = {}, {}, set()
    for stream, topic, fields in plan:
        if topic not in topics:
            raise ValueError(f"replay: bag {bag} has no topic {topic} (topics: {sorted(topics)})")
        type_name = normalise_type(topics[topic].type)
        want = app.expected_types[stream]
        if type_name != want:
            # as the live node: every message of a wrong type is rejected, unread
            wrong[topic] = Sample(None, None, None, "wrong_type",
                                  f"message of type {type_name} on {app.topic_of(stream)}, expected {want}")
            fields = ()
        elif not _numeric_columns(topics[topic], fields):
            # a mapped field the type lacks (a mistyped parameter): the live node counts it
            # on every message, with the field getter's words, so these go message by message
            by_message.add(topic)
            fields = ()
        wanted[topic] = tuple(_column_paths(fields))
    cols = read_topic_columns(bag, wanted, undecodable="report")
    out = []
    for stream, topic, _ in plan:
        c = cols[topic]
        if topic in by_message:
            recs = list(reader.records([topic]))
            decoded = {}
            malformed = {}
            for row, rec in enumerate(recs):
                try:
                    decoded[row] = decode(c.type_name, rec.data)
                except Exception as exc:  # noqa: BLE001 - counted and reported, like live
                    malformed[row] = app.malformed(stream, app.expected_types[stream], exc)
            n = len(recs)
            out.append(_Stream(stream, np.array([r.log_time for r in recs], np.int64), np.zeros(n, np.int64),
                               np.zeros((n, 0)), malformed, decoded))
            continue
        malformed, decoded = {}, {}
        if topic not in wrong:
            for row, (_why, data) in c.undecodable.items():
                try:       # the live node's decoder has the last word on these bytes
                    decoded[row] = decode(c.type_name, data)
                except Exception as exc:  # noqa: BLE001 - counted and reported, like live
                    malformed[row] = app.malformed(stream, app.expected_types[stream], exc)
        out.append(_Stream(stream, c.log_time_ns, c.stamp_ns, c.values, malformed, decoded,
                           wrong.get(topic)))
    return out


def _numeric_columns(info: Any, fields) -> bool:
    """Whether every one of ``fields`` is a numeric column of the topic's stored type."""
    from fdi_monitor.bag.codec import CodecError, codec_for

    try:
        numeric = set(codec_for(info.type, info.definition).numeric_fields())
    except CodecError:
        return False
    return all(f in numeric for f in _column_paths(fields))


def _column_paths(fields) -> list[str]:
    """Field paths of the pipeline's mapping (``position[2]``) as column paths (``position.2``)."""
    return [f.replace("[", ".").replace("]", "") for f in fields]


def read_inputs(app: ObserverApp, bag: str | Path) -> ReplayInputs:
    """Every input message of ``bag`` → the samples the live node's pairing makes of them,
    in the order the recorder received the messages (log time, then measurement first).

    Pairing by stamp is judged in bulk where each stream's stamps increase strictly, both
    streams carry the same stamps and no message would wait longer than the pairing window
    or beyond its queue (the clean stretches of a recording, see :func:`_pair_stretches`):
    every pair then completes when its second message arrives, as
    :class:`~fdi_monitor.pipeline.PairSync` does.  Around the irregularities (lost,
    repeated, reordered messages, a new time base) each message goes through the app's
    pairing one by one; so does every message when a topic holds a wrong type or a
    message only the backend's decoder reads.

    Raises
    ------
    ValueError
        The bag lacks an input topic (the message lists the bag's topics).
    """
    streams = _read_streams(app, bag)
    fast = _pair_in_bulk(app, streams)
    return fast if fast is not None else _pair_one_by_one(app, streams)


def _merged_order(streams: list[_Stream]) -> np.ndarray:
    """(N, 2) ``(stream, row)`` of every message in receive order (log time, stream)."""
    order = np.concatenate([np.stack([s.log_ns, np.full(s.log_ns.size, s.stream), np.arange(s.log_ns.size)],
                                     axis=1) for s in streams])
    order = order[np.lexsort((order[:, 1], order[:, 0]))] if order.size else order.reshape(0, 3)
    return order[:, 1:]


def _samples_in_columns(app: ObserverApp, pos: np.ndarray, t: np.ndarray, yrows: np.ndarray,
                        urows: np.ndarray, extra: dict[int, Sample]) -> ReplayInputs:
    """Samples completing at receive positions ``pos`` (stamps ``t``, topic values) plus
    ``extra`` (receive position → sample of a malformed message), in receive order."""
    Y = yrows * app.y_map.scales
    U = urows * app.u_map.scales
    problems: dict[int, tuple] = {}
    bad = np.flatnonzero(~(np.isfinite(Y).all(axis=1) & np.isfinite(U).all(axis=1)))
    n = len(pos)
    order = np.argsort(np.concatenate([pos, np.fromiter(extra, np.int64, len(extra))]), kind="stable")
    inverse = np.empty(len(order), np.int64)
    inverse[order] = np.arange(len(order))
    t_all = np.concatenate([t, np.zeros(len(extra), np.int64)])[order]
    has = np.concatenate([np.ones(n, bool), np.zeros(len(extra), bool)])[order]
    m, p = U.shape[1], Y.shape[1]
    U_all = np.concatenate([U, np.zeros((len(extra), m))])[order]
    Y_all = np.concatenate([Y, np.zeros((len(extra), p))])[order]
    for i in bad:          # the exact problem and text of the pair (ObserverApp.combine)
        smp = app.combine(int(t[i]), app.y_map.convert(yrows[i]), app.u_map.convert(urows[i]))
        problems[int(inverse[i])] = (smp.problem, smp.detail, smp.bad_outputs)
    for j, smp in enumerate(extra.values()):
        problems[int(inverse[n + j])] = (smp.problem, smp.detail, smp.bad_outputs)
    return ReplayInputs(t_all, has, U_all, Y_all, problems)


def _pair_in_bulk(app: ObserverApp, streams: list[_Stream]) -> ReplayInputs | None:
    """The samples of a recording, its clean stretches paired in bulk (see
    :func:`read_inputs`); None when it must go message by message throughout."""
    if any(s.decoded or s.wrong_type is not None for s in streams):
        return None
    order = _merged_order(streams)
    # receive position of every message; the malformed ones become samples right there
    position = [np.empty(s.log_ns.size, np.int64) for s in streams]
    for s in streams:
        sel = order[:, 0] == s.stream
        position[s.stream][order[sel, 1]] = np.flatnonzero(sel)
    extra = dict(sorted((int(position[s.stream][row]), smp) for s in streams for row, smp in s.malformed.items()))
    good = []
    for s in streams:
        keep = np.ones(s.log_ns.size, bool)
        keep[np.fromiter(s.malformed, np.int64, len(s.malformed))] = False
        good.append(np.flatnonzero(keep))
    if app.single:
        s, rows = streams[0], good[0]
        n_y = len(app.y_map)
        return _samples_in_columns(app, position[0][rows], s.stamp_ns[rows], s.values[rows, :n_y],
                                   s.values[rows, n_y:], extra)
    pos = [position[0][good[0]], position[1][good[1]]]
    if any(p.size > 1 and not np.all(np.diff(p) > 0) for p in pos):
        return None                          # a stream received out of its stored order
    return _pair_stretches(app, streams, good, pos, extra, order.shape[0])


def _pair_stretches(app, streams, good, pos, extra, n_messages) -> ReplayInputs:
    """Two input streams: the recording cut where both streams have delivered the same
    stamps (``sync points``); a piece between two of them is paired in bulk when it is clean
    and the pairing is idle (:meth:`PairSync.idle`), else message by message through the
    app's pairing, as are the pieces after it until the pairing is idle again.

    A piece is clean when both streams carry the same stamps in it, each increasing
    strictly, and no message would wait longer than the pairing window or beyond its
    queue: each pair then completes when its second message arrives, as
    :class:`~fdi_monitor.pipeline.PairSync` does."""
    from fdi_monitor.pipeline.mapping import Extracted

    S = [streams[0].stamp_ns[good[0]], streams[1].stamp_ns[good[1]]]
    n0, n1 = S[0].size, S[1].size
    # per receive position: messages of each stream received so far (good ones only)
    arrived = np.zeros((2, n_messages), np.int64)
    arrived[0, pos[0]] = 1
    arrived[1, pos[1]] = 1
    count = np.cumsum(arrived, axis=1)
    m = min(n0, n1)
    same = np.zeros(max(n0, n1) + 1, bool)
    same[:m] = S[0][:m] == S[1][:m]
    c = count[0]
    at_sync = (count[0] == count[1]) & (c > 0) & same[np.maximum(c - 1, 0)]
    # message-level cleanness, for a piece that starts from an idle pairing
    ok = [np.zeros(n0, bool), np.zeros(n1, bool)]
    sync = app.sync
    for st in (0, 1):
        mine, theirs, stamps = pos[st], pos[1 - st], S[st]
        i = np.arange(stamps.size)
        inc = np.ones(stamps.size, bool)
        inc[1:] = np.diff(stamps) > 0
        n_other = np.searchsorted(theirs, mine)
        waiting = n_other <= i
        oldest = stamps[np.minimum(n_other, max(stamps.size - 1, 0))] if stamps.size else stamps
        given_up = waiting & ((oldest < stamps - sync.window_ns) | (i - n_other + 1 > sync.max_pending))
        ok[st] = inc & same[i] & ~given_up
    clean_at = np.ones(n_messages, bool)
    clean_at[pos[0]] = ok[0]
    clean_at[pos[1]] = ok[1]
    # pieces: (start, end) receive positions, the last one ending at the last message
    ends = np.flatnonzero(at_sync) + 1
    if not ends.size or ends[-1] != n_messages:
        ends = np.append(ends, n_messages)
    starts = np.concatenate([[0], ends[:-1]])
    bad_before = np.concatenate([[0], np.cumsum(~clean_at)])
    piece_clean = (bad_before[ends] - bad_before[starts]) == 0
    piece_clean[-1] &= bool(at_sync[-1]) if n_messages else True
    # message-by-message material
    model = [streams[st].values * app.mapping(st).scales for st in (0, 1)]
    finite = [np.isfinite(model[st]).all(axis=1) for st in (0, 1)]
    by_pos = np.full((n_messages, 2), -1, np.int64)       # position → (stream, row)
    for st in (0, 1):
        by_pos[pos[st], 0] = st
        by_pos[pos[st], 1] = good[st]
    bulk_idx: list[np.ndarray] = []                         # pair indices paired in bulk
    single: list[tuple[int, int, Sample]] = []              # (position, order, sample)
    last_pair: int | None = None                            # index of the last bulk pair

    def one_by_one(a: int, b: int) -> None:
        for p in range(a, b):
            st, row = int(by_pos[p, 0]), int(by_pos[p, 1])
            if st < 0:
                continue                                   # a malformed message (extra)
            s = streams[st]
            ex = Extracted(model[st][row]) if finite[st][row] else app.mapping(st).convert(s.values[row])
            for j, smp in enumerate(app.samples(st, int(s.stamp_ns[row]), ex)):
                single.append((p, j, smp))

    # runs of consecutive clean / not clean pieces
    change = np.flatnonzero(np.diff(piece_clean.astype(np.int8))) + 1
    run_starts = np.concatenate([[0], change]).astype(int)
    run_ends = np.concatenate([change, [len(starts)]]).astype(int)
    for r0, r1 in zip(run_starts.tolist(), run_ends.tolist()):
        q = r0
        if piece_clean[r0]:
            # after an irregular run the pairing may still hold messages: piece by piece
            # until it is idle, then the rest of the run at once
            while q < r1 and not sync.idle():
                one_by_one(int(starts[q]), int(ends[q]))
                q += 1
            if q < r1:
                a, b = int(starts[q]), int(ends[r1 - 1])
                if b > a:
                    k0, k1 = (int(count[0, a - 1]) if a else 0), int(count[0, b - 1])
                    bulk_idx.append(np.arange(k0, k1))
                    last_pair = k1 - 1
            continue
        if last_pair is not None:
            # the pairing as the bulk pieces left it: idle at the last pair's stamp
            t_last = int(S[0][last_pair])
            sync.add(0, t_last, None)
            sync.add(1, t_last, None)
            last_pair = None
        one_by_one(int(starts[r0]), int(ends[r1 - 1]))
    idx = np.concatenate(bulk_idx) if bulk_idx else np.zeros(0, np.int64)
    # bulk pairs: complete with their second message
    ppos = np.maximum(pos[0][idx], pos[1][idx]) if idx.size else idx
    rows_y, rows_u = good[0][idx], good[1][idx]
    K = idx.size + len(single) + len(extra)
    keys = np.concatenate([ppos, np.array([p for p, _, _ in single], np.int64),
                           np.fromiter(extra, np.int64, len(extra))])
    sub = np.concatenate([np.zeros(idx.size, np.int64), np.array([j for _, j, _ in single], np.int64),
                          np.zeros(len(extra), np.int64)])
    order = np.lexsort((sub, keys))
    inverse = np.empty(K, np.int64)
    inverse[order] = np.arange(K)
    U = np.zeros((K, len(app.u_map)))
    Y = np.zeros((K, len(app.y_map)))
    t = np.zeros(K, np.int64)
    has = np.zeros(K, bool)
    problems: dict[int, tuple] = {}
    at = inverse[:idx.size]
    Y[at] = model[0][rows_y]
    U[at] = model[1][rows_u]
    t[at] = S[0][idx]
    has[at] = True
    bad = np.flatnonzero(~(finite[0][rows_y] & finite[1][rows_u]))
    for i in bad:          # the exact problem and text of the pair (ObserverApp.combine)
        smp = app.combine(int(S[0][idx[i]]), app.y_map.convert(streams[0].values[rows_y[i]]),
                          app.u_map.convert(streams[1].values[rows_u[i]]))
        problems[int(at[i])] = (smp.problem, smp.detail, smp.bad_outputs)
    others = [smp for _, _, smp in single] + list(extra.values())
    for k, smp in zip(inverse[idx.size:].tolist(), others):
        if smp.t_ns is not None:
            t[k] = smp.t_ns
            has[k] = True
        if smp.u is not None:
            U[k] = smp.u
            Y[k] = smp.y
        if smp.problem is not None:
            problems[k] = (smp.problem, smp.detail, smp.bad_outputs)
    return ReplayInputs(t, has, U, Y, problems, vectorised=not single)


def _pair_one_by_one(app: ObserverApp, streams: list[_Stream]) -> ReplayInputs:
    """Message by message through the app's pairing (any recording).  The unit conversion
    and the finiteness check are done for all rows at once; a row with a non-finite value
    goes through :meth:`StreamMapping.convert` for the live node's words."""
    from fdi_monitor.pipeline.mapping import Extracted

    by_stream = {s.stream: s for s in streams}
    n_y = len(app.y_map)
    maps = [(app.y_map, app.u_map)] if app.single else [(app.y_map,), (app.u_map,)]
    model, finite, stamps = {}, {}, {}
    for s in streams:
        if s.wrong_type is not None or not s.values.shape[1]:
            continue
        scales = np.concatenate([m.scales for m in maps[s.stream]])
        model[s.stream] = s.values * scales
        finite[s.stream] = np.isfinite(model[s.stream]).all(axis=1).tolist()
        stamps[s.stream] = s.stamp_ns.tolist()
    samples: list[Sample] = []
    for stream, i in _merged_order(streams).tolist():
        s = by_stream[stream]
        if s.wrong_type is not None:
            samples.append(s.wrong_type)
        elif i in s.malformed:
            samples.append(s.malformed[i])
        elif i in s.decoded:
            samples += app.samples_from_message(stream, s.decoded[i])
        elif app.single:
            row = model[0][i]
            if finite[0][i]:
                samples.append(app.combine(stamps[0][i], Extracted(row[:n_y]), Extracted(row[n_y:])))
            else:
                raw = s.values[i]
                samples.append(app.combine(stamps[0][i], app.y_map.convert(raw[:n_y]),
                                           app.u_map.convert(raw[n_y:])))
        else:
            ex = Extracted(model[stream][i]) if finite[stream][i] else \
                app.mapping(stream).convert(s.values[i])
            samples += app.samples(stream, stamps[stream][i], ex)
    K = len(samples)
    U = np.zeros((K, len(app.u_map)))
    Y = np.zeros((K, len(app.y_map)))
    problems = {}
    for k, smp in enumerate(samples):
        if smp.u is not None:
            U[k] = smp.u
            Y[k] = smp.y
        if smp.problem is not None:
            problems[k] = (smp.problem, smp.detail, smp.bad_outputs)
    t = np.fromiter((0 if smp.t_ns is None else smp.t_ns for smp in samples), np.int64, K)
    has = np.fromiter((smp.t_ns is not None for smp in samples), bool, K)
    return ReplayInputs(t, has, U, Y, problems, vectorised=False)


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
    seconds: dict[str, float] = field(default_factory=dict)   # wall time per stage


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
        Called with one line per stage (decoded, monitored, written): a long replay is
        never silent.

    Returns
    -------
    ReplayResult
        With ``seconds`` the wall time of each stage (``read``, ``monitor``, ``collect``,
        ``write``).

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
    seconds = {}
    t0 = time.perf_counter()
    inputs = read_inputs(app, bag)
    seconds["read"] = time.perf_counter() - t0
    say(f"decoded {len(inputs)} input samples in {seconds['read']:.1f} s")
    t1 = time.perf_counter()
    run = app.core.process_columns(inputs.t_ns, inputs.U, inputs.Y, inputs.problems,
                                   has_stamp=inputs.has_stamp)
    seconds["monitor"] = time.perf_counter() - t1
    say(f"monitored {len(inputs)} samples in {seconds['monitor']:.1f} s")
    t2 = time.perf_counter()
    res = _collect(app, run)
    seconds["collect"] = time.perf_counter() - t2
    if out is not None:
        t3 = time.perf_counter()
        res.out_path = write_output_bag(out, app, res, run, compression)
        seconds["write"] = time.perf_counter() - t3
        say(f"wrote {res.t_ns.size} samples and {len(res.diagnostics)} statuses in {seconds['write']:.1f} s")
    res.seconds = seconds
    return res


def _collect(app: ObserverApp, run) -> ReplayResult:
    """The replay's columns from the core's batch run (as ``ObserverApp.outputs_of`` gives
    them per sample: topic units, three entries)."""
    cfg = app.config
    nl = len(app.channels)
    stamps = run.stamps()
    A = stamps.size
    outputs = {}
    for key, name, scale in (("estimate", "y_hat", app.y_to_topic), ("residual", "residual", app.y_to_topic),
                             ("fault", "fault_estimate", app.fault_to_topic),
                             ("evaluation", "evaluation", app.fault_to_topic)):
        col = run.column(name)
        v = np.zeros((A, 3))
        if A:
            col = np.asarray(col, float).reshape(A, -1)
            v[:, :col.shape[1]] = col * scale[:col.shape[1]]
        outputs[key] = v

    def cols(name, dtype, fallback):
        c = run.column(name)
        return np.asarray(c, dtype).reshape(A, nl) if A else np.zeros((0, nl), fallback)

    return ReplayResult(
        t_ns=stamps.astype(np.int64), outputs=outputs,
        detected=cols("detected", bool, bool), level=cols("level", int, int),
        threshold=cols("threshold", float, float) * app.fault_to_topic,
        diagnostics=[(st, recs) for _, st, recs in run.statuses], counts=dict(app.core.guard.counts),
        channels=app.channels,
        topics={k: getattr(cfg, k + "_topic") for k in OUTPUT_KEYS} | {"diagnostics": cfg.diagnostics_topic})


def write_output_bag(out: str | Path, app: ObserverApp, result: ReplayResult, run,
                     compression: str = "zstd") -> Path:
    """Write what the live node would have published, in the order it publishes (per
    sample: its ``/diagnostics`` first, then the four vectors), each message logged at its
    stamp; the vectors encoded column by column (:func:`fdi_monitor.bag.encode_columns`,
    the bytes the message classes write), the statuses by the DDS backend's classes."""
    from fdi_monitor.bag import BagWriter, encode_columns
    from fdi_monitor.bag.qos import qos_from_runtime
    from fdi_monitor.runtime import dds_msgs, qos as rqos

    msgs = dds_msgs.packages()
    cfg = app.config
    offered = [qos_from_runtime(rqos.RELIABLE_KEEP_ALL if int(cfg.output_qos_depth) == 0
                                else rqos.QoSProfile(depth=int(cfg.output_qos_depth)))]
    w = BagWriter(out, compression=compression,
                  custom_data={"fdi_monitor.replay": "offline batch replay of the observer pipeline"})
    vec = msgs.geometry_msgs.Vector3Stamped
    channels = [w.add_topic(getattr(cfg, k + "_topic"), vec, offered) for k in OUTPUT_KEYS]
    ch_diag = w.add_topic(cfg.diagnostics_topic, msgs.diagnostic_msgs.DiagnosticArray, offered)
    stamps = result.t_ns
    schema = w.schema(_VEC_TYPE)       # the definition stored in the bag: its codec
    payloads = [encode_columns(_VEC_TYPE, cfg.plant, stamps, result.outputs[k], _VEC_FIELDS,
                               definition=schema.definition if schema is not None else None)
                for k in OUTPUT_KEYS]
    accepted = run.accepted().tolist()
    statuses = run.statuses
    write = w.write
    si = 0
    for a, (k, t) in enumerate(zip(accepted, stamps.tolist())):
        while si < len(statuses) and statuses[si][0] <= k:
            _, st, recs = statuses[si]
            write(ch_diag, st, to_msg(recs, st, msgs).serialize())
            si += 1
        for ch, data in zip(channels, payloads):
            write(ch, t, data[a])
    for _, st, recs in statuses[si:]:
        write(ch_diag, st, to_msg(recs, st, msgs).serialize())
    w.close()
    return Path(out)


def read_observer_outputs(bag: str | Path, preset: str | None = None, params: dict | None = None
                          ) -> dict[str, Any]:
    """Observer outputs recorded in a bag (live or replay): per output key the stamps (ns)
    and values (K, 3), and the ``/diagnostics`` statuses ``(stamp, records)``."""
    from fdi_monitor.bag import BagReader, read_topic_columns

    p = preset_parameters(preset)
    p.update(params or {})
    reader = BagReader(bag)
    topics = {key: p[key + "_topic"] for key in OUTPUT_KEYS}
    present = {t: _VEC_FIELDS for t in topics.values() if t in reader.topics}
    cols = read_topic_columns(bag, present) if present else {}
    out: dict[str, Any] = {}
    for key, topic in topics.items():
        c = cols.get(topic)
        out[key] = (c.stamp_ns, c.values) if c is not None else (np.zeros(0, np.int64), np.zeros((0, 3)))
    diag_topic = p["diagnostics_topic"]
    out["diagnostics"] = []
    if diag_topic in reader.topics:
        from fdi_monitor.bag.columns import read_payloads

        # located by the chunk indexes: the diagnostics are few among many vector messages
        log_ns, payloads = read_payloads(bag, diag_topic)
        type_name = reader.topics[diag_topic].type
        for i in np.argsort(log_ns, kind="stable"):
            out["diagnostics"].append(from_msg(decode(type_name, payloads[i])))
    return out


def _sample_statuses(diags) -> list:
    """The statuses that describe samples: without the STALE and the timer reports (those
    depend on the node clock, which a replay does not have), and without the live node's
    running totals of messages the middleware dropped and the input-lag guard discarded (a
    replay reads a bag, not a middleware, and is never behind)."""
    live_only = (MIDDLEWARE_DROPPED_KEY, OVERLOAD_DROPPED_KEY)

    def sample_values(values):
        return [kv for kv in values if kv[0] not in live_only]

    return [(st, [(r.name, r.level, r.message, sample_values(r.values)) for r in recs]) for st, recs in diags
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
