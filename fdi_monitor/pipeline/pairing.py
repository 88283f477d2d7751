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
    themselves, however far back.  The stream then starts afresh from that message; what
    still waits from the old base is given up.  One stamp far ahead of the stream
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
        self._old_partner: list[int | None] = [None, None]   # see add(): after a new base
        self._pending: list[dict[int, Any]] = [{}, {}]
        self._before_jump: list[int | None] = [None, None]   # latest stamp before a far-future one
        self._latest: list[int | None] = [None, None]

    def waiting(self, stream: int) -> int:
        """How many messages of ``stream`` wait for their partner."""
        return len(self._pending[stream])

    def idle(self) -> bool:
        """Nothing waits, no step back is under way and both streams are at the same stamp:
        the state in which the pairing of one more pair of equal stamps (in either order)
        only depends on that stamp (the offline replay pairs clean stretches in bulk from
        such a state)."""
        return (not self._pending[0] and not self._pending[1] and not self._back[0] and not self._back[1]
                and self._old_partner == [None, None] and self._latest[0] == self._latest[1])

    def add(self, stream: int, t_ns: int, item: Any) -> list[tuple[str, Any]]:
        """One message of ``stream`` (0 or 1) stamped ``t_ns``.

        Returns
        -------
        list of (kind, payload)
            ``("pair", (item_0, item_1))`` when its partner was waiting; ``("unpaired", t)``
            / ``("overload", t)`` for every message given up (see the class notes);
            ``("duplicate", t)`` / ``("out_of_order", t)`` when ``t_ns`` repeats or goes
            back on its own stream.  Empty when the message now waits for its partner.
        """
        other = 1 - stream
        mine, theirs = self._pending[stream], self._pending[other]
        latest = self._latest[stream]
        out: list[tuple[str, Any]] = []
        back = self._back[stream]
        before = self._before_jump[stream]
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
            # a new time base on this stream: its waiting messages are from the old one, and
            # so are the other stream's that are far ahead of the new base
            out += [("unpaired", t) for t in mine]
            mine.clear()
            # until the other stream moves, its newest stamp is from the old base
            self._old_partner[stream] = self._latest[other]
            for t in [t for t in theirs if t - t_ns > self.jump_ns]:
                theirs.pop(t)
                out.append(("unpaired", t))
        else:
            back.clear()
            if latest is not None and t_ns - latest > self.jump_ns:
                self._before_jump[stream] = latest     # far ahead: a stray, or a new base
            elif before is not None and latest is not None and t_ns > latest:
                self._before_jump[stream] = None       # the new base holds
        # the other stream's messages older than this stamp lost their partner for good
        # (pending dicts are in stamp order: each stream's stamps increase) — unless this
        # stamp is far ahead of the other stream's time base (a stray stamp, or a new base
        # not reached by the other stream yet)
        partner_latest = self._latest[other]
        on_base = partner_latest is None or t_ns - partner_latest <= self.jump_ns
        if partner_latest != self._old_partner[stream]:
            self._old_partner[stream] = None
        while theirs and on_base:
            old = next(iter(theirs))
            if old >= t_ns:
                break
            theirs.pop(old)
            out.append(("unpaired", old))
        self._latest[stream] = t_ns
        if t_ns in theirs:
            mate = theirs.pop(t_ns)
            return [("pair", (item, mate) if stream == 0 else (mate, item))] + out
        if (partner_latest is not None and 0 < partner_latest - t_ns <= self.jump_ns
                and partner_latest != self._old_partner[stream]):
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
        while len(mine) > self.max_pending:
            old = next(iter(mine))
            mine.pop(old)
            out.append(("overload", old))
        return out
