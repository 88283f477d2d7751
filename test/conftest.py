"""Test-wide settings: DDS discovery stays on loopback, and every test session gets its
own DDS domain so concurrent runs on one machine do not see each other."""
import os
import random

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(random.Random(os.getpid()).randint(100, 200)))
