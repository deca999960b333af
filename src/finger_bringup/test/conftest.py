"""DDS isolation for tests that start real nodes: one domain per test session, loopback only."""
import os

import pytest

os.environ["ROS_DOMAIN_ID"] = str(10 + os.getpid() % 200)
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"


@pytest.fixture
def context():
    """An rclpy context of the test's own, shut down after it."""
    rclpy = pytest.importorskip("rclpy")
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.try_shutdown(context=ctx)
