import math

import pytest

from fmc_controller import FiniteMemoryController, pi_controller


def test_fmc_arithmetic_by_hand():
    c = FiniteMemoryController((2.0, -1.0, 0.5), bias=0.1, activation="tanh", scale=100.0, p_max=1e4)
    s = c.initial_state(pressure=50.0)
    u, s = c.step(s, measurement=0.3, reference=0.1)  # e = 0.2, memory [0.2, 0, 0]
    assert u == pytest.approx(50.0 + 100.0 * math.tanh(2.0 * 0.2 + 0.1))
    u2, s = c.step(s, measurement=0.0, reference=0.1)  # e = -0.1, memory [-0.1, 0.2, 0]
    assert u2 == pytest.approx(u + 100.0 * math.tanh(2.0 * -0.1 - 1.0 * 0.2 + 0.1))
    assert s.errors == pytest.approx((-0.1, 0.2, 0.0)) and c.memory_units == 2


def test_output_is_clipped_to_the_pressure_range():
    c = FiniteMemoryController((-1e6,), p_max=2e4)
    u, s = c.step(c.initial_state(), 0.0, 1.0)
    assert u == 2e4
    u, s = c.step(s, 1.0, 0.0)
    assert u == 0.0


def test_pi_equals_a_textbook_incremental_pi():
    kp, ki, dt = 3e4, 5e4, 0.05
    c = pi_controller(kp, ki, dt, p_max=1e9)
    s = c.initial_state(pressure=1e4)
    u_ref, e_prev = 1e4, 0.0
    for theta, ref in [(0.0, 0.2), (0.05, 0.2), (0.12, 0.25), (0.3, 0.25), (0.26, 0.25)]:
        err = ref - theta
        u_ref += kp * (err - e_prev) + ki * dt * err
        e_prev = err
        u, s = c.step(s, theta, ref)
        assert u == pytest.approx(u_ref)


def test_bad_values_are_refused():
    with pytest.raises(ValueError, match="finite"):
        FiniteMemoryController((float("nan"), 1.0))
    with pytest.raises(ValueError, match="activation"):
        FiniteMemoryController((1.0,), activation="relu6")
    with pytest.raises(ValueError, match="kp"):
        pi_controller(float("inf"), 1.0, 0.05)
