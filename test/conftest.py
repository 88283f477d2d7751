"""Test-wide settings: DDS discovery stays on loopback, and every test session gets its
own DDS domain so concurrent runs on one machine do not see each other."""
import os
import random

import pytest

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(random.Random(os.getpid()).randint(100, 200)))


@pytest.fixture
def dds_backend():
    """Run a test on the DDS backend whatever backend the host would pick; shut the runtime
    down and restore the previous choice afterwards."""
    from fdi_monitor import runtime

    previous = runtime.select_backend("dds")
    yield
    runtime.shutdown()
    runtime.select_backend(previous)
