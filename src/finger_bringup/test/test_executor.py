"""The executor the nodes spin in: the SingleThreadedExecutor (with ri.loop_spin, or plain), or FINGER_EXECUTOR=events."""
import pytest

rclpy = pytest.importorskip("rclpy")

from rclpy.executors import SingleThreadedExecutor  # noqa: E402

from finger_common import ros_interface as ri  # noqa: E402


def test_the_default_is_the_single_threaded_executor(context, monkeypatch):
    monkeypatch.delenv(ri.EXECUTOR_VARIABLE, raising=False)
    assert isinstance(ri.make_executor(context), SingleThreadedExecutor)


def test_events_is_chosen_by_the_variable_but_never_for_the_recorder(context, monkeypatch):
    monkeypatch.setenv(ri.EXECUTOR_VARIABLE, "events")
    try:
        from rclpy.experimental import EventsExecutor  # noqa: F401
    except ImportError:
        assert isinstance(ri.make_executor(context), SingleThreadedExecutor)  # an older rclpy
    else:
        assert not isinstance(ri.make_executor(context), SingleThreadedExecutor)
    assert isinstance(ri.make_executor(context, events=False), SingleThreadedExecutor)


def test_a_bad_value_names_the_variable(context, monkeypatch):
    monkeypatch.setenv(ri.EXECUTOR_VARIABLE, "fast")
    with pytest.raises(ValueError, match="FINGER_EXECUTOR='fast': must be one of 'single', 'plain', 'events'"):
        ri.make_executor(context)


def test_plain_is_rclpys_executor_alone(context, monkeypatch):
    monkeypatch.setenv(ri.EXECUTOR_VARIABLE, "plain")
    assert ri.executor_choice() == "plain" and isinstance(ri.make_executor(context), SingleThreadedExecutor)
    monkeypatch.delenv(ri.EXECUTOR_VARIABLE)
    assert ri.executor_choice() == "single" and ri.executor_choice(events=False) == "single"
