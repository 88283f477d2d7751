"""Test-wide settings: DDS discovery stays on loopback, and every test session gets its
own DDS domain so concurrent runs on one machine do not see each other.

``FDI_MONITOR_BACKEND=rclpy`` (the second run of ``make test``, in the ROS 2 environment)
makes a missing or broken rclpy a session error instead of skipped tests.

**Each test runs once where the backend cannot matter.**  ``make test`` runs the suite on
the Cyclone DDS backend, then on rclpy.  The first run records which test modules never
touched the middleware (no call into :mod:`fdi_monitor.runtime`'s backend, no subprocess)
and passed in full; the rclpy run deselects exactly those, as long as the module's file is
byte for byte the one recorded (its SHA-256), and says so in its header.  The record is
made anew on every DDS run, so it cannot go stale as tests change; without one (``make
test-ros`` alone, or ``--cache-clear``) the rclpy run runs everything.
"""
import hashlib
import os
import random
import subprocess
from pathlib import Path

import pytest

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(random.Random(os.getpid()).randint(100, 200)))


def pytest_sessionstart(session):
    if os.environ.get("FDI_MONITOR_BACKEND", "").strip().lower() != "rclpy":
        return
    try:
        import rclpy  # noqa: F401
        from rclpy.serialization import serialize_message  # noqa: F401
    except ImportError as exc:
        raise pytest.UsageError(f"FDI_MONITOR_BACKEND=rclpy but rclpy does not import ({exc}); "
                                "install the ROS 2 wheels: pip install -e '.[test,ros]'") from exc


def pytest_report_header(config):
    from fdi_monitor import runtime

    return runtime.describe_backend()


@pytest.fixture
def dds_backend():
    """Run a test on the DDS backend whatever backend the host would pick; shut the runtime
    down and restore the previous choice afterwards."""
    from fdi_monitor import runtime

    previous = runtime.select_backend("dds")
    yield
    runtime.shutdown()
    runtime.select_backend(previous)


@pytest.fixture
def rclpy_backend():
    """Run a test on the rclpy backend (skipped where rclpy does not import, which the
    ROS 2 run of ``make test`` turns into a session error); shut down and restore after."""
    pytest.importorskip("rclpy")
    from fdi_monitor import runtime

    previous = runtime.select_backend("rclpy")
    yield
    runtime.shutdown()
    runtime.select_backend(previous)


# ---------------------------------------------------------------- middleware-free record
_RECORD_KEY = "fdi_monitor/middleware_free_modules"
_state = {"module": None, "touched": set(), "unclean": set(), "seen": set(), "deselected": 0}


def _backend_choice() -> str:
    return os.environ.get("FDI_MONITOR_BACKEND", "").strip().lower()


def _touch(*_args, **_kwargs) -> None:
    if _state["module"] is not None:
        _state["touched"].add(_state["module"])


def _file_hash(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def pytest_configure(config):
    if _backend_choice() != "dds":
        return
    # what counts as using the middleware: choosing/using the runtime's backend in this
    # process, or starting any process (nodes, the command line, the ros2 tool)
    from fdi_monitor import runtime

    get_backend = runtime._get_backend

    def recording_get_backend():
        _touch()
        return get_backend()

    runtime._get_backend = recording_get_backend
    popen_init = subprocess.Popen.__init__

    def recording_popen_init(self, *args, **kwargs):
        _touch()
        popen_init(self, *args, **kwargs)

    subprocess.Popen.__init__ = recording_popen_init


def pytest_collectstart(collector):
    if isinstance(collector, pytest.Module):
        _state["module"] = collector.nodeid


def pytest_runtest_logstart(nodeid, location):
    _state["module"] = nodeid.split("::", 1)[0]


def pytest_runtest_logreport(report):
    module = report.nodeid.split("::", 1)[0]
    _state["seen"].add(module)
    if report.outcome != "passed":
        _state["unclean"].add(module)


def pytest_sessionfinish(session, exitstatus):
    if _backend_choice() != "dds" or getattr(session.config, "cache", None) is None or not _state["seen"]:
        return
    root = Path(str(session.config.rootpath))
    free = sorted(_state["seen"] - _state["touched"] - _state["unclean"])
    record = dict(session.config.cache.get(_RECORD_KEY, {}))
    for module in _state["seen"]:
        record.pop(module, None)
    record.update({m: _file_hash(root / m) for m in free if (root / m).is_file()})
    session.config.cache.set(_RECORD_KEY, record)


def pytest_collection_modifyitems(config, items):
    if _backend_choice() != "rclpy" or getattr(config, "cache", None) is None:
        return
    record = config.cache.get(_RECORD_KEY, {})
    if not record:
        return
    root = Path(str(config.rootpath))
    hashes: dict[str, bool] = {}

    def recorded(module: str) -> bool:
        if module not in hashes:
            path = root / module
            hashes[module] = module in record and path.is_file() and _file_hash(path) == record[module]
        return hashes[module]

    keep = [item for item in items if not recorded(item.nodeid.split("::", 1)[0])]
    dropped = [item for item in items if recorded(item.nodeid.split("::", 1)[0])]
    if dropped:
        config.hook.pytest_deselected(items=dropped)
        items[:] = keep
        _state["deselected"] = len({i.nodeid.split("::", 1)[0] for i in dropped})


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    if _state["deselected"]:
        terminalreporter.write_line(
            f"{_state['deselected']} test module(s) deselected on rclpy: they use no middleware and passed "
            "in full on the DDS backend in this checkout (record in .pytest_cache; see test/conftest.py)")
