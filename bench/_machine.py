"""The machine the benchmarks run on: what they print about its CPU idle configuration, and
an optional PM QoS request that keeps idle CPUs polling (Linux: the summary prints what it can
read, the request fails with the OS's error where there is no PM QoS device).

Why it matters (docs/nodes.md, "Waking from idle"): a node at 1 kHz idles between samples;
where an idle CPU halts, the next sample finds the caches cold and costs several times more.
"""
from __future__ import annotations

import os
import struct

_PM_QOS = "/dev/cpu_dma_latency"
_PM_QOS_NONE_US = 2_000_000_000   # the kernel's default value: no constraint requested


def _read(path: str) -> str | None:
    try:
        with open(path) as f:
            return f.read().strip()
    except OSError:
        return None


def _pm_qos_target_us() -> int | None:
    """The current aggregate CPU latency constraint in µs (None: not readable, needs root)."""
    try:
        fd = os.open(_PM_QOS, os.O_RDONLY)
    except OSError:
        return None
    try:
        data = os.read(fd, 4)
        return struct.unpack("i", data)[0] if len(data) == 4 else None
    finally:
        os.close(fd)


def idle_summary() -> str:
    """The CPU idle configuration: the cpuidle driver; on a KVM guest with the haltpoll driver,
    the guest's halt-polling window ``guest_halt_poll_ns`` (0: an idle vCPU halts at once and
    the host may run other work on its core); the PM QoS CPU latency constraint."""
    parts = [f"{os.cpu_count()} CPUs"]
    driver = _read("/sys/devices/system/cpu/cpuidle/current_driver")
    if driver:
        parts.append(f"cpuidle driver {driver}")
    window = _read("/sys/module/haltpoll/parameters/guest_halt_poll_ns")
    if window is not None:
        parts.append(f"guest_halt_poll_ns {window}")
    target = _pm_qos_target_us()
    if target is not None:
        parts.append(f"PM QoS CPU latency {target} us" if target < _PM_QOS_NONE_US else "PM QoS CPU latency none")
    return ", ".join(parts)


def hold_cpu_latency(max_us: int) -> int:
    """Request that no CPU enters an idle state with an exit latency above ``max_us`` µs, for as
    long as the returned file descriptor stays open (the kernel drops the request when the
    process exits): the PM QoS interface that cyclictest and tuned's latency profiles use.
    0 leaves only the polling idle state: idle CPUs spin instead of halting, for every process
    on the machine.  Raises ``OSError``: ``PermissionError`` without root, ``FileNotFoundError``
    without the device."""
    if max_us < 0:
        raise ValueError(f"cpu latency {max_us} us: expected >= 0")
    fd = os.open(_PM_QOS, os.O_WRONLY)
    os.write(fd, struct.pack("i", max_us))
    return fd
