"""Helpers of the tests that run nodes as real OS processes (ROS 2 command line, mixed
backends): start one with its output collected line by line, wait for a line, stop it the
way Ctrl-C in a terminal does (SIGINT to its process group)."""
from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def backend_env(backend: str, **extra) -> dict:
    """The test process's environment with ``FDI_MONITOR_BACKEND`` set (loopback only)."""
    env = dict(os.environ, FDI_MONITOR_BACKEND=backend, PYTHONUNBUFFERED="1",
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    env.update(extra)
    return env


def _default_sigint():
    # a child of a non-interactive shell may inherit SIGINT ignored; a terminal's Ctrl-C
    # reaches a node with the default disposition
    signal.signal(signal.SIGINT, signal.SIG_DFL)


class Proc:
    """A child process in its own process group, its stdout+stderr read by a thread."""

    def __init__(self, argv, env, cwd=None):
        self.argv = [str(a) for a in argv]
        self.popen = subprocess.Popen(self.argv, env=env, cwd=cwd, text=True,
                                      stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                      start_new_session=True, preexec_fn=_default_sigint)
        self.lines: list[str] = []
        self._queue: queue.Queue = queue.Queue()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        for line in self.popen.stdout:
            self.lines.append(line.rstrip("\n"))
            self._queue.put(line)
        self._queue.put(None)

    @property
    def output(self) -> str:
        return "\n".join(self.lines)

    def wait_for(self, predicate, timeout: float) -> bool:
        """True once a line satisfies ``predicate`` (False on timeout or end of output)."""
        if any(predicate(line) for line in list(self.lines)):
            return True
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            try:
                line = self._queue.get(timeout=max(0.0, min(0.5, end - time.monotonic())))
            except queue.Empty:
                continue
            if line is None:
                return any(predicate(x) for x in list(self.lines))
            if predicate(line.rstrip("\n")):
                return True
        return False

    def running(self) -> bool:
        return self.popen.poll() is None

    def interrupt(self, timeout: float = 30.0) -> int:
        """SIGINT to the process group (as Ctrl-C), then the exit code."""
        if self.running():
            os.killpg(self.popen.pid, signal.SIGINT)
        return self.wait(timeout)

    def wait(self, timeout: float) -> int:
        try:
            rc = self.popen.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.kill()
            raise AssertionError(f"{self.argv} did not exit within {timeout} s:\n{self.output}")
        self._reader.join(timeout=5.0)
        return rc

    def kill(self):
        if self.running():
            try:
                os.killpg(self.popen.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            self.popen.wait(timeout=10)


def python_argv(code: str, *args) -> list:
    """argv that runs ``code`` in this interpreter (the ROS 2 environment's Python)."""
    return [sys.executable, "-c", code, *args]
