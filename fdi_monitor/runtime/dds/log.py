"""Console logging of the DDS backend's nodes, shaped like rclpy's ``RcutilsLogger``.

A node's logger writes ``[LEVEL] [<epoch s>] [<logger name>]: message`` on stderr (the
rcutils console format) and understands the keyword arguments rclpy's logger takes for
rate limiting: ``once``, ``throttle_duration_sec`` and ``skip_first``, each keyed by the
calling line, as rcutils keys them.
"""
from __future__ import annotations

import sys
import time

__all__ = ["Logger", "LOG_LEVELS"]

#: Severity names accepted by ``--log-level`` and :meth:`Logger.set_level`.
LOG_LEVELS = {"debug": 10, "info": 20, "warn": 30, "warning": 30, "error": 40, "fatal": 50,
              "unset": 0}
_LEVEL_NAMES = {10: "DEBUG", 20: "INFO", 30: "WARN", 40: "ERROR", 50: "FATAL"}


class Logger:
    """A named console logger with a severity threshold.

    Parameters
    ----------
    name : str
        Logger name (the node's, with the namespace as dotted prefix).
    level : int
        Messages below this severity (``LOG_LEVELS`` values) are dropped.
    """

    def __init__(self, name: str, level: int = 20):
        self.name = name
        self._level = level
        self._once: set = set()
        self._last: dict = {}

    def set_level(self, level) -> None:
        """Set the threshold: a name of :data:`LOG_LEVELS` or its number."""
        if isinstance(level, str):
            try:
                level = LOG_LEVELS[level.lower()]
            except KeyError:
                raise ValueError(f"set_level: level={level!r}, expected one of "
                                 f"{sorted(LOG_LEVELS)}") from None
        self._level = int(level)

    def _log(self, level: int, message, once=False, throttle_duration_sec=None, skip_first=False,
             **_ignored) -> bool:
        if level < self._level:
            return False
        caller = sys._getframe(2)
        key = caller.f_code.co_filename, caller.f_lineno
        if once:
            if key in self._once:
                return False
            self._once.add(key)
        if skip_first and key not in self._last:
            self._last[key] = time.monotonic()
            return False
        if throttle_duration_sec is not None:
            now = time.monotonic()
            last = self._last.get(key)
            if last is not None and now - last < throttle_duration_sec and not skip_first:
                return False
            self._last[key] = now
        sys.stderr.write(f"[{_LEVEL_NAMES[level]}] [{time.time():.9f}] [{self.name}]: {message}\n")
        sys.stderr.flush()
        return True

    def debug(self, message, **kw) -> bool:
        return self._log(10, message, **kw)

    def info(self, message, **kw) -> bool:
        return self._log(20, message, **kw)

    def warning(self, message, **kw) -> bool:
        return self._log(30, message, **kw)

    warn = warning

    def error(self, message, **kw) -> bool:
        return self._log(40, message, **kw)

    def fatal(self, message, **kw) -> bool:
        return self._log(50, message, **kw)
