"""A DDS content filter on an rclpy subscription, through rcl (rclpy on Jazzy has no API for it).

The loop's nodes use none; this is for the checks that show why (benchmarks/bench_content_filter.py,
test_content_filter.py). A filter would let Fast DDS drop a flood of what a node refuses (NaN
states, stale commands) before the node wakes: a reader of 6 000 NaN states a second spent 7.0 s
of CPU in 8 s without one, 1.7 s with one (docs/ros-graph.md). But in Jazzy (rmw_fastrtps 8.4,
Fast DDS 2.14):

- turning a filter on or off destroys the subscription's DataReader and makes a new one, so what
  it had queued is lost and it must be matched again (rmw_fastrtps' set_content_filter);
- changing a filter's parameters in place crashed the reading process (SIGSEGV);
- a writer whose liveliness lease is infinite (rclpy's and rclcpp's default) filters for such a
  reader in its own process, and crashed whenever the reader changed its filter for 16 s
  (eProsima/Fast-DDS#4878 reports the same crash in plain writes). A node that filtered would put
  every user's default-QoS writer of its topic at risk: the loop's own writers therefore offer a
  lease (ros_interface.CONTROL_WRITER_QOS), so that a stranger's filtered reader cannot crash them.

``set_content_filter(subscription, "")`` lifts a filter. Fast DDS's comparisons: ``a > b`` and
``a < b`` are false for NaN, ``a >= b`` and ``a <= b`` true (they are ``not (a < b)``).
"""
from __future__ import annotations

import ctypes
import functools


@functools.cache
def _rcl():
    """librcl as rclpy loaded it (dlopen by its soname finds the loaded library), or None."""
    try:
        lib = ctypes.CDLL("librcl.so")
        pointer = ctypes.c_void_p
        lib.rcl_subscription_content_filter_options_init.argtypes = [
            pointer, ctypes.c_char_p, ctypes.c_size_t, pointer, pointer]
        lib.rcl_subscription_set_content_filter.argtypes = [pointer, pointer]
        lib.rcl_subscription_content_filter_options_fini.argtypes = [pointer, pointer]
        lib.rcl_subscription_is_cft_enabled.argtypes = [pointer]
        lib.rcl_subscription_is_cft_enabled.restype = ctypes.c_bool
        lib.reset_error = ctypes.CDLL("librcutils.so").rcutils_reset_error  # rcl_reset_error is a macro
        lib.reset_error.argtypes = []
    except (OSError, AttributeError):
        return None
    return lib


class _Options(ctypes.Structure):
    """rcl_subscription_content_filter_options_t, room to spare: a string, a string array, an allocator."""

    _fields_ = [("bytes", ctypes.c_char * 256)]


def set_content_filter(subscription, expression: str, parameters: tuple[str, ...] = ()) -> bool:
    """Set ``expression`` (DDS SQL, ``%0``... for ``parameters``) as ``subscription``'s content filter,
    or lift it with ``""``. Returns whether a filter is on afterwards (False where the RMW has none).
    An expression that does not parse leaves rmw_fastrtps' reader broken: its next wait crashes."""
    lib = _rcl()
    if lib is None:
        return False
    with subscription.handle:
        pointer = ctypes.c_void_p(subscription.handle.pointer)
        options = _Options()
        argv = (ctypes.c_char_p * max(1, len(parameters)))(*[p.encode() for p in parameters])
        if lib.rcl_subscription_content_filter_options_init(pointer, expression.encode(), len(parameters),
                                                            argv, ctypes.byref(options)) != 0:
            lib.reset_error()
            return False
        try:
            if lib.rcl_subscription_set_content_filter(pointer, ctypes.byref(options)) != 0:
                lib.reset_error()
                return False
        finally:
            lib.rcl_subscription_content_filter_options_fini(pointer, ctypes.byref(options))
        return bool(lib.rcl_subscription_is_cft_enabled(pointer))
