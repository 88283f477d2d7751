"""Pairing of the two input streams (measurement, input) by exact header stamp."""
from __future__ import annotations

from typing import Any

__all__ = ["PairSync"]


class PairSync:
    """Pair two streams by exact header stamp, with a queue bounded by stamp time.

    Each stream arrives in stamp order (one reliable publisher), but the two streams may be
    delivered in runs of one and then the other (an executor draining a backlog), so a
    message waits for its partner however many messages of its own stream come in between,
    as long as it is not older than ``window_ns`` behind its stream's newest stamp.  It is
    given up — reported, never silently dropped — when

    * the *other* stream has already delivered a later stamp (its partner cannot come):
      ``unpaired``;
    * it is older than ``window_ns`` behind the newest stamp of its own stream (a silent
      partner stream): ``unpaired``;
    * more than ``max_pending`` messages wait (memory bound under overload): ``overload``.

    A step back on a stream is ``duplicate`` or ``out_of_order``, judged on the stream's own
    sequence only so that the verdict does not depend on how the two streams interleave
    (live and replay agree) — unless it is a new time base on that stream (a restarted
    publisher, a bag played in a loop): ``resync`` consecutive steps back, consistent among
    themselves, however far back.  The stream then starts a new *epoch* from that message.
    Only messages of the same epoch pair: a step back repeats stamps (a bag played in a loop
    repeats every one), and while the other stream still delivers its old base (the rest of
    a run of one topic, a lagging publisher) its messages must pair with the first stream's
    old messages still waiting, never with the new ones that carry the same stamps but
    other values.  A stream's messages of an epoch the other stream has left are given up,
    and so are those of an older epoch once the stream's new base has advanced by
    ``window_ns``.  One stamp far ahead of the stream
    (more than ``jump_ns``) waits like any other without giving up the messages before it;
    when the stream then goes on from where it was, that stamp was a stray and is given up
    alone.

    Parameters
    ----------
    window_ns : int
        Longest wait of a message for its partner, in stamp time (ns), ``> 0``.
    max_pending : int
        Most messages kept waiting per stream, ``≥ 1``.
    jump_ns : int
        A step forward larger than this is off the stream's time base, ``> 0``.
    resync : int
        Consecutive consistent steps back that make a new time base, ``≥ 1``.

    Raises
    ------
    ValueError
        A parameter is out of range (the message names it).
    """

    def __init__(self, window_ns: int, max_pending: int = 100_000, jump_ns: int = 10_000_000_000,
                 resync: int = 3):
        if not int(window_ns) > 0:
            raise ValueError(f"PairSync: `window_ns` = {window_ns!r}: must be > 0")
        if not int(max_pending) >= 1:
            raise ValueError(f"PairSync: `max_pending` = {max_pending!r}: must be ≥ 1")
        if not int(jump_ns) > 0:
            raise ValueError(f"PairSync: `jump_ns` = {jump_ns!r}: must be > 0")
        self.window_ns = int(window_ns)
        self.max_pending = int(max_pending)
        self.jump_ns = int(jump_ns)
        self.resync = max(1, int(resync))
        self._back: list[list[int]] = [[], []]    # consecutive steps back, per stream
        # per stream: how many new time bases it took by stepping back (its epoch), and the
        # messages waiting for their partner, per epoch (stamp → item, in stamp order).  A
        # step back repeats stamps (a bag played in a loop repeats every one of them): only
        # messages of the same epoch may pair, or one stream's new base would pair with the
        # other's old one wherever their stamps coincide.
        self._epoch = [0, 0]
        self._pending: list[dict[int, dict[int, Any]]] = [{0: {}}, {0: {}}]
        self._base_start: list[int | None] = [None, None]   # first stamp of the stream's epoch
        self._before_jump: list[int | None] = [None, None]   # latest stamp before a far-future one
        self._latest: list[int | None] = [None, None]

    def waiting(self, stream: int) -> int:
        """How many messages of ``stream`` wait for their partner."""
        pending = self._pending[stream]
        if len(pending) == 1:
            return len(pending[self._epoch[stream]])
        return sum(len(d) for d in pending.values())

    def discard_through(self, t_ns: int) -> int:
        """Give up, without reporting them, the waiting messages stamped no later than
        ``t_ns`` on both streams (their partners were discarded unmonitored by a live
        node's overload guard, which counts them); returns how many."""
        n = 0
        for pending in self._pending:
            for waiting in pending.values():
                old = [t for t in waiting if t <= t_ns]
                for t in old:
                    del waiting[t]
                n += len(old)
        return n

    def idle(self) -> bool:
        """Nothing waits, no step back is under way and both streams are at the same stamp
        of the same time base: the state in which the pairing of one more pair of equal
        stamps (in either order) only depends on that stamp (the offline replay pairs clean
        stretches in bulk from such a state)."""
        return (self.waiting(0) == 0 and self.waiting(1) == 0 and not self._back[0] and not self._back[1]
                and self._epoch[0] == self._epoch[1] and self._latest[0] == self._latest[1])

    def _prune(self, out: list) -> None:
        # a stream's messages of epoch e wait for the other stream's messages of epoch e,
        # which can only come while the other stream is not past e
        for st in (0, 1):
            for e in [e for e in self._pending[st] if e < self._epoch[1 - st]]:
                out += [("unpaired", t) for t in self._pending[st].pop(e)]
            self._pending[st].setdefault(self._epoch[st], {})

    def add(self, stream: int, t_ns: int, item: Any) -> list[tuple[str, Any]]:
        """One message of ``stream`` (0 or 1) stamped ``t_ns``.

        Returns
        -------
        list of (kind, payload)
            ``("pair", (item_0, item_1))`` when its partner was waiting; ``("unpaired", t)``
            / ``("overload", t)`` for every message given up (see the class notes);
            ``("duplicate", t)`` / ``("out_of_order", t)`` when ``t_ns`` repeats or goes
            back on its own stream.  Empty when the message now waits for its partner.

        Notes
        -----
        After a new time base on one stream (a step back) the other stream still delivers
        its old one for a while (a run of one topic, or a lagging publisher): those messages
        pair with the first stream's messages of the old base still waiting, never with its
        new ones; the new ones wait until the other stream steps back too.
        """
        other = 1 - stream
        latest = self._latest[stream]
        out: list[tuple[str, Any]] = []
        back = self._back[stream]
        before = self._before_jump[stream]
        mine = self._pending[stream][self._epoch[stream]]
        if (latest is not None and before is not None and before < t_ns <= latest
                and latest - t_ns > self.jump_ns):
            # back on the sequence that one far-future stamp interrupted: that stamp was the
            # stray, not this one (it is given up; the stream goes on from here)
            for t in [t for t in mine if t - t_ns > self.jump_ns]:
                mine.pop(t)
                out.append(("unpaired", t))
            latest = self._latest[stream] = before
            self._before_jump[stream] = None
        if latest is not None and t_ns <= latest:
            if not (back and 0 < t_ns - back[-1] <= self.jump_ns):
                back.clear()
            back.append(t_ns)
            # however far back: one stray stamp must not move the stream's time base (and
            # give up every message waiting for its partner), only `resync` consistent ones
            if len(back) < self.resync:
                return out + [("duplicate" if t_ns == latest else "out_of_order", t_ns)]
            back.clear()
            # a new time base on this stream: a new epoch.  Its messages of the old one keep
            # waiting while the other stream may still deliver their partners (see _prune)
            self._epoch[stream] += 1
            self._base_start[stream] = t_ns
            self._before_jump[stream] = None
            self._prune(out)
            mine = self._pending[stream][self._epoch[stream]]
        else:
            back.clear()
            if latest is not None and t_ns - latest > self.jump_ns:
                self._before_jump[stream] = latest     # far ahead: a stray, or a new base
            elif before is not None and latest is not None and t_ns > latest:
                self._before_jump[stream] = None       # the new base holds
        self._latest[stream] = t_ns
        mine_epoch, their_epoch = self._epoch[stream], self._epoch[other]
        theirs = self._pending[other].get(mine_epoch, {})
        # the other stream's messages of this epoch older than this stamp lost their partner
        # for good (each stream's stamps increase within an epoch) — unless this stamp is
        # far ahead of the other stream's time base (a stray stamp, or a new base not
        # reached by the other stream yet)
        partner_latest = self._latest[other] if their_epoch == mine_epoch else None
        on_base = partner_latest is None or t_ns - partner_latest <= self.jump_ns
        while theirs and on_base:
            old = next(iter(theirs))
            if old >= t_ns:
                break
            theirs.pop(old)
            out.append(("unpaired", old))
        if t_ns in theirs:
            mate = theirs.pop(t_ns)
            return [("pair", (item, mate) if stream == 0 else (mate, item))] + out
        if their_epoch > mine_epoch:
            # the other stream has left this time base: this message's partner cannot come
            out.append(("unpaired", t_ns))
            return out
        if partner_latest is not None and 0 < partner_latest - t_ns <= self.jump_ns:
            out.append(("unpaired", t_ns))   # the partner stream is past this stamp already
            return out
        mine[t_ns] = item
        # a stamp far ahead of this stream's own sequence gives up nothing by its window (it
        # may be a stray: the messages waiting before it still have their partners to come)
        ref = t_ns if self._before_jump[stream] is None else self._before_jump[stream]
        horizon = ref - self.window_ns
        while mine:
            old = next(iter(mine))
            if old >= horizon:
                break
            mine.pop(old)
            out.append(("unpaired", old))
        # messages of an older epoch wait at most the window, counted on the new base
        start = self._base_start[stream]
        if len(self._pending[stream]) > 1 and start is not None and t_ns - start > self.window_ns:
            for e in [e for e in self._pending[stream] if e < mine_epoch]:
                out += [("unpaired", t) for t in self._pending[stream].pop(e)]
        while (len(mine) > self.max_pending
               or (len(self._pending[stream]) > 1 and self.waiting(stream) > self.max_pending)):
            e = min(e for e, d in self._pending[stream].items() if d)
            old = next(iter(self._pending[stream][e]))
            self._pending[stream][e].pop(old)
            out.append(("overload", old))
        return out
