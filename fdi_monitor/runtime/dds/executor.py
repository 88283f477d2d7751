"""The DDS backend's single-threaded executor: one DDS WaitSet, fair draining, timers.

Callbacks run in the thread that spins, never on a DDS thread, as with rclpy's default
executor.  One wake-up runs, in this order:

1. the subscriptions with data, **round-robin**: each ready reader gives at most
   :data:`~fdi_monitor.runtime.dds.endpoints.TAKE_MAX` samples per pass, and passes repeat
   while a reader still had a full batch.  Two streams that are paired downstream
   (measurement and input) therefore arrive interleaved in blocks of at most ``TAKE_MAX``
   samples, however far behind the executor is; draining one topic until it is empty
   would let the other's samples pile up unpaired;
2. the timers that are due, also between two passes of step 1, so that a sustained input
   rate cannot starve a timer (a diagnostics timer stays on time under load);
3. about once a second, the subscriptions' readability check (``docs/runtime.md``, "What
   cannot be read") and the delivery of what it found to ``on_incompatible``.
"""
from __future__ import annotations

import time
import weakref

from fdi_monitor.runtime.dds.endpoints import TAKE_MAX
from fdi_monitor.runtime.dds.events import check_readability

__all__ = ["Executor"]

_MAX_WAIT_SLICE_NS = 100_000_000   # signal handlers run between waits: bounds shutdown latency
_READABILITY_PERIOD_NS = 1_000_000_000


class Executor:
    """Single-threaded executor over the subscriptions and timers of its nodes.

    Parameters
    ----------
    context : fdi_monitor.runtime.dds.context.Context
    """

    def __init__(self, context):
        from cyclonedds.core import GuardCondition

        self._context = context
        self._nodes: list = []
        self._guard = GuardCondition(context.participant)
        context.register_guard(self._guard)
        self._waitset = None
        self._dirty = True
        self._woken = False
        self._subs: list = []
        self._timers: list = []
        self._overrides_checked: set = set()
        self._next_check_ns = 0

    def add_node(self, node) -> bool:
        if node in self._nodes:
            return False
        self._nodes.append(node)
        node._executor_ref = weakref.ref(self)
        self._dirty = True
        return True

    def remove_node(self, node) -> None:
        if node in self._nodes:
            self._nodes.remove(node)
            node._executor_ref = None
            self._dirty = True

    def mark_dirty(self) -> None:
        """A node added or removed an entity: rebuild the wait set before the next wait."""
        self._dirty = True
        self.wake()

    def wake(self) -> None:
        self._woken = True
        self._guard.set(True)

    def _rebuild(self):
        from cyclonedds.core import WaitSet

        self._waitset = WaitSet(self._context.participant)
        self._waitset.attach(self._guard)
        self._subs = [sub for node in self._nodes for sub in node._subscriptions]
        self._timers = [timer for node in self._nodes for timer in node._timers]
        for sub in self._subs:
            self._waitset.attach(sub.condition)
        self._dirty = False

    def _check_overrides(self):
        checked = self._overrides_checked
        if all(id(node) in checked for node in self._nodes):
            return   # every node checked already (the per-wake-up common case)
        declared = set()
        for node in self._nodes:
            declared.update(node._parameters)
        for node in self._nodes:
            if id(node) not in checked:
                node.check_parameter_overrides(declared)
                checked.add(id(node))

    def spin_once(self, timeout_sec: float | None = None) -> bool:
        """Wait up to ``timeout_sec`` (None: until work) and run ready callbacks once.

        Returns True if at least one callback ran.

        Raises
        ------
        ParameterError
            A node was given an override it did not declare (checked on the first spin).
        """
        ctx = self._context
        if ctx.shutdown_requested:
            return False
        self._check_overrides()
        if self._dirty or self._waitset is None:
            self._rebuild()
        monotonic_ns = time.monotonic_ns
        deadline = None if timeout_sec is None else monotonic_ns() + int(max(0.0, timeout_sec) * 1e9)
        while True:
            now = monotonic_ns()
            wait_ns = _MAX_WAIT_SLICE_NS
            for t in self._timers:
                if not t.canceled and t.next_ns - now < wait_ns:
                    wait_ns = max(0, t.next_ns - now)
            if deadline is not None and deadline - now < wait_ns:
                wait_ns = max(0, deadline - now)
            triggered = self._waitset.wait(wait_ns) if wait_ns > 0 else 0
            if triggered and self._woken:
                self._woken = False
                self._guard.set(False)
            if ctx.shutdown_requested:
                return False
            if self._dirty:
                self._rebuild()
            ran = self._run_ready()
            if triggered and not ran:
                # woken with nothing to do: the guard was set from elsewhere (Context.wake_all)
                self._guard.set(False)
            if ran or (deadline is not None and monotonic_ns() >= deadline):
                return ran

    def _run_timers(self) -> bool:
        ran = False
        now = time.monotonic_ns()
        for timer in self._timers:
            if not timer.canceled and now >= timer.next_ns:
                timer.advance(now)
                timer.callback()
                ran = True
                if self._context.shutdown_requested or self._dirty:
                    break
        return ran

    def _run_ready(self) -> bool:
        """Round-robin over the ready subscriptions, timers between passes, then the
        readability check.

        Every sample taken from a reader reaches its callback: a shutdown requested inside
        a callback (or by a signal) ends the round only between two takes, never in the
        middle of a batch, so nothing taken is dropped; what the readers still hold is
        left to :meth:`drain`.
        """
        ran = False
        ctx = self._context
        ready = self._subs
        while ready:
            full = []
            for sub in ready:
                if sub._reader is None:
                    continue
                samples = sub.take_samples(TAKE_MAX)
                if not samples:
                    continue
                callback = sub.callback
                for sample in samples:
                    callback(sample)
                ran = True
                if ctx.shutdown_requested or self._dirty:
                    return ran   # stop, or rebuild first (a callback added or removed an entity)
                if len(samples) == TAKE_MAX:
                    # a full batch: the reader may hold more; fewer means it was drained and
                    # whatever arrived since keeps its read condition triggered, so the next
                    # wait returns at once (no extra empty take per wake-up)
                    full.append(sub)
            ready = full
            if ready and self._run_timers():
                ran = True
                if ctx.shutdown_requested or self._dirty:
                    return ran
        if self._run_timers():
            ran = True
            if ctx.shutdown_requested or self._dirty:
                return ran
        now = time.monotonic_ns()
        if now >= self._next_check_ns or any(sub.problems.recheck for sub in self._subs):
            self._next_check_ns = now + _READABILITY_PERIOD_NS
            for sub in self._subs:
                if sub._reader is not None:
                    check_readability(sub, ctx.graph)
        for sub in self._subs:
            if sub.problems._pending:
                sub.deliver_problems()
                ran = True
        return ran

    def drain(self, timeout_sec: float = 2.0) -> int:
        """Deliver what the subscriptions' readers already hold; returns how many samples.

        Takes round-robin until every reader is empty or ``timeout_sec`` has passed
        (checked between batches, so a batch already taken is always delivered in full).
        Nothing is waited for: samples still in flight or published later are not included.
        Timers do not run.  Used by :func:`fdi_monitor.runtime.shutdown` after a requested
        shutdown.
        """
        if not timeout_sec >= 0:
            raise ValueError(f"drain: timeout_sec={timeout_sec!r}, expected seconds >= 0")
        end = time.monotonic() + timeout_sec
        delivered = 0
        busy = True
        while busy and time.monotonic() < end:
            busy = False
            for node in list(self._nodes):
                for sub in list(node._subscriptions):
                    if sub._reader is None:
                        continue
                    samples = sub.take_samples()
                    for sample in samples:
                        sub.callback(sample)
                    delivered += len(samples)
                    busy = busy or bool(samples)
        return delivered

    def spin(self) -> None:
        """Run callbacks until shutdown is requested (signal, ``runtime.shutdown()``)."""
        while not self._context.shutdown_requested:
            self.spin_once(None)

    def spin_until(self, predicate, timeout_sec: float | None = None) -> bool:
        """Spin until ``predicate()`` is true (returns True) or the timeout (returns False)."""
        end = None if timeout_sec is None else time.monotonic() + timeout_sec
        while not predicate():
            if self._context.shutdown_requested:
                return False
            remaining = None if end is None else end - time.monotonic()
            if remaining is not None and remaining <= 0:
                return bool(predicate())
            self.spin_once(min(remaining, 0.05) if remaining is not None else 0.05)
        return True

    def shutdown(self, drain_timeout_sec: float | None = None) -> None:
        """Detach every node; first :meth:`drain` the readers if ``drain_timeout_sec`` is
        given (the nodes are detached even if a drained callback raises)."""
        try:
            if drain_timeout_sec is not None and not self._context._shutdown:
                self.drain(drain_timeout_sec)
        finally:
            for node in list(self._nodes):
                self.remove_node(node)
            self._waitset = None
