"""Fixtures of the tests that start real nodes (their DDS domain is the session's: ../../../conftest.py)."""
import pytest


@pytest.fixture
def context():
    """An rclpy context of the test's own, shut down after it."""
    rclpy = pytest.importorskip("rclpy")
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.try_shutdown(context=ctx)
