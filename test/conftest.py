"""Test-wide settings: DDS discovery stays on loopback, and every test session gets its
own DDS domain so concurrent runs on one machine do not see each other.

``FDI_MONITOR_BACKEND=rclpy`` (the second run of ``make test``, in the ROS 2 environment)
makes a missing or broken rclpy a session error instead of skipped tests.
"""
import os
import random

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
