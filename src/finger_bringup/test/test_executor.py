"""The executor the nodes spin in: the SingleThreadedExecutor unless FINGER_EXECUTOR=events asks."""
import pytest

rclpy = pytest.importorskip("rclpy")

from rclpy.executors import SingleThreadedExecutor  # noqa: E402

from finger_common import ros_interface as ri  # noqa: E402


@pytest.fixture
def context():
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.try_shutdown(context=ctx)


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
