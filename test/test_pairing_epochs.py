"""Pairing across a new time base: a bag played in a loop repeats every stamp, so while one
topic is already on the new pass and the other still delivers the old one, equal stamps must
not pair messages of different passes (docs/reliability.md, "Pairing")."""
import numpy as np
import pytest

from fdi_monitor.pipeline import ObserverApp, ObserverConfig, PairSync, preset_parameters
from fdi_monitor.pipeline import status as dg
from fdi_monitor.pipeline.mapping import Extracted

MS = 1_000_000
PASS_ROWS, SECOND_ROWS = 340, 400      # the reliability suite's loop: 0.34 s, then back


def _deliver(seqs, lead_stream, lag, run):
    """Messages of both streams in the order an executor may hand them over: ``lag``
    messages of ``lead_stream`` first, then runs of ``run`` of each in turn."""
    order = [(lead_stream, m) for m in seqs[lead_stream][:lag]]
    pos = [0, 0]
    pos[lead_stream] = lag
    turn = 1 - lead_stream
    while pos[0] < len(seqs[0]) or pos[1] < len(seqs[1]):
        order += [(turn, m) for m in seqs[turn][pos[turn]:pos[turn] + run]]
        pos[turn] += run
        turn = 1 - turn
    return order


@pytest.mark.parametrize("lag", [0, 100, 250, 339, 345, 400])
@pytest.mark.parametrize("run", [1, 50, 256])
@pytest.mark.parametrize("lead_stream", [0, 1])
def test_a_loop_never_pairs_messages_of_different_passes(lag, run, lead_stream):
    base = 36_670 * MS
    # item: (pass, row); stamps repeat from the second pass on
    seqs = [[(base + k * MS, (0, k)) for k in range(PASS_ROWS)]
            + [(base + k * MS, (1, k)) for k in range(SECOND_ROWS)] for _ in (0, 1)]
    s = PairSync(window_ns=10_000 * MS, max_pending=100_000, jump_ns=10_000 * MS, resync=3)
    pairs, lost = [], []
    for stream, (t, item) in _deliver(seqs, lead_stream, lag, run):
        for kind, payload in s.add(stream, t, item):
            (pairs if kind == "pair" else lost).append(payload)
    assert all(y == u for y, u in pairs), [p for p in pairs if p[0] != p[1]][:5]
    # every pair of both passes is formed but the few a new base costs on each stream
    # (resync − 1 steps back are rejected before a stream follows the new base)
    assert len(pairs) >= PASS_ROWS + SECOND_ROWS - 2, len(pairs)
    assert s.waiting(0) == s.waiting(1) == 0


def test_messages_of_the_old_pass_wait_no_longer_than_the_window():
    """A stream that steps back while the other never does (one publisher restarted alone):
    the messages of the old base do not wait for ever, nor do the new ones."""
    s = PairSync(window_ns=50 * MS, max_pending=1000, jump_ns=10_000 * MS, resync=3)
    for k in range(100):
        s.add(0, (1000 + k) * MS, k)          # stream 0 runs ahead by 100 messages
    for k in range(200):
        s.add(0, k * MS, k)                   # then steps back, and goes on
    assert s.waiting(0) <= 51


def _dfim_rows(seed, n):
    from dfim_fdi.registration import DfimAdapter

    b = DfimAdapter(seed, "monitoring", {"speed": {"type": "step", "amplitude": 10.0, "start": 2.6,
                                                    "end": 2.8}}, None).next_block(n)
    return np.round(b["t"] * 1e9).astype(np.int64), b["u"], b["y"]


@pytest.mark.parametrize("lag", [0, 250, 400])
def test_a_bag_loop_delivered_in_runs_raises_no_false_error_on_the_dfim(lag):
    """The reliability suite's bag-loop case without middleware: 0.34 s of data, the stamps
    back to its start (the values go on), 0.8 s of clean data, a 10 rpm speed-sensor fault.
    With the measurement topic 250 or 400 messages ahead of the input, messages of the two
    passes used to pair wherever their stamps coincided: the monitor saw inputs and outputs
    0.34 s apart and raised ERROR on all three channels (seed 61, the suite's)."""
    t, U, Y = _dfim_rows(61, 2800)
    first = 1000
    rows = list(range(first, 2800))
    stamps = [int(t[r]) for r in rows[:PASS_ROWS]] + [int(t[first + k]) for k in range(len(rows) - PASS_ROWS)]
    fault_ns = stamps[2600 - first]
    app = ObserverApp(ObserverConfig.from_params(preset_parameters("dfim")))
    seqs = [[(ts, Y[r] if st == 0 else U[r]) for ts, r in zip(stamps, rows)] for st in (0, 1)]
    false, hits, pending = [], [], []
    for stream, (ts, values) in _deliver(seqs, 0, lag, 50):
        pending += app.samples(stream, ts, Extracted(np.asarray(values, float) * app.mapping(stream).scales))
        if pending and not app.backlogged():
            for o in app.process(pending):
                for j, r in enumerate(o.statuses or ()):
                    if r.level == dg.ERROR:
                        (hits if o.stamp_ns >= fault_ns and j == 0 else false).append((o.stamp_ns, r.name))
            pending = []
    assert not [f for f in false if f[0] < fault_ns], false[:5]
    assert hits and (hits[0][0] - fault_ns) * 1e-9 < 0.15, hits[:1]
