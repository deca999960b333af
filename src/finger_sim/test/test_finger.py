"""Behaviour of the whole finger: static curve, dynamics, limits, failures, state handling."""
import math

import numpy as np
import pytest

from finger_sim import (ConfigError, ElementInversionError, FingerConfig, FingerModel, FingerSim, FingerSimError,
                        FingerState, InvalidCommandError, NewtonDivergenceError, build_mesh)
from finger_sim.config import linear_finger
from finger_sim.geometry import FingerGeometry
from finger_sim.pressure import loop_area


def test_mesh_is_deterministic_and_near_its_target():
    a, b = build_mesh(FingerGeometry(), 500), build_mesh(FingerGeometry(), 500)
    assert np.array_equal(a.nodes, b.nodes) and np.array_equal(a.triangles, b.triangles)
    assert 475 <= a.n_nodes <= 525
    assert len(a.chambers) == 7 and len(a.clamped) >= 3 and len(a.tip_face) >= 3
    assert set(np.unique(a.region)) == {0, 1}


def test_the_mesh_is_the_same_whatever_the_cpus_simd_level():
    """Its numbering once followed numpy's unstable sort, whose tie order differs between AVX2 and
    AVX-512: the shipped reduced model then refused to load on another machine. A mesh (and its
    model id) must not depend on the CPU: built here with numpy's SIMD dispatch at its best and
    with AVX2 and above switched off, the 8k-node quadratic mesh is the same to the bit."""
    import hashlib
    import os
    import subprocess
    import sys

    code = ("import hashlib, numpy as np; from finger_sim import FingerGeometry, build_mesh; "
            "m = build_mesh(FingerGeometry(), 8000, 30.0, 2); "
            "print(hashlib.sha256(m.nodes.tobytes() + m.elements.tobytes()).hexdigest())")
    digests = set()
    for disabled in ("", "X86_V3 X86_V4"):
        env = dict(os.environ, NPY_DISABLE_CPU_FEATURES=disabled)
        out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
        digests.add(out.stdout.strip())
    m = build_mesh(FingerGeometry(), 8000, 30.0, 2)
    assert digests == {hashlib.sha256(m.nodes.tobytes() + m.elements.tobytes()).hexdigest()}


def test_rest_state_outputs(default_model):
    m = default_model
    o = m.observe(m.initial_state())
    assert o.tip_angle == 0.0 and o.chord_angle == pytest.approx(0.0, abs=1e-12)
    g = m.config.geometry
    cavities = sum((x1 - x0) * (y1 - y0) for x0, y0, x1, y1 in map(g.chamber_rect, range(g.n_chambers)))
    assert o.chamber_volume == pytest.approx(cavities * g.depth, rel=1e-12)
    np.testing.assert_allclose(o.tip_position, [g.length, g.height / 2], atol=1e-12)
    assert m.node_mass.sum() == pytest.approx(m.elements.volume.sum() * m.config.material.density)


def test_static_curve_is_monotone_and_smooth(default_model):
    m = default_model
    pressures = np.linspace(0, m.config.limits.p_max, 11)[1:]
    s, angles = m.initial_state(), [0.0]
    for p in pressures:
        s = m.equilibrium(s, p)
        angles.append(m.observe(s).tip_angle)
    d = np.diff(angles)
    assert np.all(d > 0), np.degrees(angles)
    # smooth: the slope changes by at most 30 % from one interval to the next
    assert np.all(np.abs(np.diff(d)) < 0.3 * d[1:]), np.degrees(d)
    # the default range: tip angle from 0 to between 60 and 120 degrees at p_max
    assert 60 < math.degrees(angles[-1]) < 120


def test_neo_hookean_reaches_60_degree_chord_without_inversion():
    m = FingerModel(linear_finger().replace(**{"limits.p_max": 60e3}))
    s, p = m.initial_state(), 0.0
    while m.observe(s).chord_angle < math.radians(60):
        p += 2.5e3
        assert p <= 60e3, "chord angle 60 deg not reached"
        s = m.equilibrium(s, p)
        assert m.min_J(s) > 0.5
    # and dynamically, through the stepping API
    sim = FingerSim(model=m)
    for _ in range(120):
        r = sim.step(p)
    assert math.degrees(r.observation.chord_angle) > 59.5 and r.min_J > 0.5


def test_step_response_is_stable_and_settles_on_the_static_angle(default_model):
    m = default_model
    assert m.config.solver.dt == 0.05
    p = m.config.limits.p_max
    sim = FingerSim(model=m)
    angles = np.array([sim.step(p).observation.tip_angle for _ in range(200)])
    static = m.observe(m.equilibrium(m.initial_state(), p)).tip_angle
    assert np.all(np.isfinite(angles))
    assert angles[-1] == pytest.approx(static, rel=1e-4)
    assert angles.max() <= static * 1.01  # no overshoot beyond 1 %
    assert np.abs(sim.state.v).max() < 1e-6  # at rest


def test_time_step_convergence():
    """Backward Euler is first order: halving the substep halves the error of theta(t = 0.4 s)."""
    cfg = linear_finger().replace(mesh_nodes=200)
    model_of = {n: FingerModel(cfg.replace(**{"solver.substeps": n})) for n in (1, 2, 4, 8, 16)}
    theta = {}
    for n, model in model_of.items():
        sim = FingerSim(model=model)
        for k in range(8):
            r = sim.step(15e3 * min(1.0, (k + 1) / 4))
        theta[n] = r.observation.tip_angle
    # successive differences theta(h) - theta(h/2) shrink by 2 per halving for a first-order method
    diffs = [theta[n] - theta[2 * n] for n in (1, 2, 4, 8)]
    ratios = [a / b for a, b in zip(diffs, diffs[1:])]
    assert all(1.5 < q < 3.0 for q in ratios), (diffs, ratios)
    assert abs(diffs[-1]) < 0.02  # h = 3 ms against 1.5 ms: about 0.7 deg


def test_save_restore_reproduces_a_trajectory_bit_for_bit(any_order_model, tmp_path):
    sim = FingerSim(model=any_order_model)
    commands = 2e4 * np.abs(np.sin(np.arange(60) * 0.1))
    for p in commands[:20]:
        sim.step(p)
    sim.save(tmp_path / "state.npz")
    copy = sim.state.copy()
    first = [sim.step(p).state.x.copy() for p in commands[20:]]
    sim.restore(tmp_path / "state.npz")
    second = [sim.step(p).state.x.copy() for p in commands[20:]]
    sim.restore(copy)
    third = [sim.step(p).state.x.copy() for p in commands[20:]]
    assert all(np.array_equal(a, b) and np.array_equal(a, c) for a, b, c in zip(first, second, third))
    sim.reset()
    assert np.array_equal(sim.state.x, any_order_model.mesh.nodes) and sim.state.time == 0.0


def test_restore_refuses_a_state_of_another_model(coarse_model, default_model, tmp_path):
    FingerSim(model=default_model).save(tmp_path / "other.npz")
    with pytest.raises(FingerSimError, match="another model"):
        FingerSim(model=coarse_model).restore(tmp_path / "other.npz")
    (tmp_path / "junk.npz").write_text("not a state")
    with pytest.raises(FingerSimError, match="junk.npz"):
        FingerState.load(tmp_path / "junk.npz")


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf"), "high", None])
def test_invalid_command_is_refused_and_state_untouched(any_order_model, bad):
    sim = FingerSim(model=any_order_model)
    sim.step(1e4)
    before = sim.state.copy()
    with pytest.raises(InvalidCommandError):
        sim.step(bad)
    assert np.array_equal(sim.state.x, before.x) and sim.state.time == before.time


def test_pressure_limits_are_applied_and_reported(any_order_model):
    m = any_order_model
    s = m.initial_state()
    r = m.step(s, -5.0)
    assert r.pressure_applied == 0.0 and r.clamped == "min"
    r = m.step(s, 10 * m.config.limits.p_max)
    assert r.pressure_applied == m.config.limits.p_max and r.clamped == "max"
    r = m.step(s, 1e3)
    assert r.pressure_applied == 1e3 and r.clamped == ""
    limited = FingerModel(m.config.replace(**{"limits.max_rate": 1e4}), mesh=m.mesh)
    r = limited.step(limited.initial_state(), 2e4)
    assert r.pressure_applied == pytest.approx(1e4 * 0.05) and r.clamped == "rate"


def test_newton_failure_carries_the_state_before_the_step(any_order_model):
    m = FingerModel(any_order_model.config.replace(**{"solver.max_iterations": 1, "solver.newton_rtol": 1e-14}),
                    mesh=any_order_model.mesh)
    s = m.initial_state()
    with pytest.raises(NewtonDivergenceError, match="did not converge in 1 iterations") as info:
        m.step(s, 2e4)
    assert np.array_equal(info.value.state.x, s.x) and info.value.pressure == 2e4


def test_inversion_raises_with_the_state_before():
    """A corotational finger one linearised step into a huge pressure turns elements inside out."""
    cfg = linear_finger().replace(**{"mesh_nodes": 200, "material.law": "corotational",
                                    "solver.mode": "linearized", "limits.p_max": 1e7})
    m = FingerModel(cfg)
    s = m.initial_state()
    with pytest.raises(ElementInversionError, match="inverted") as info:
        m.step(s, 1e7)
    assert np.array_equal(info.value.state.x, s.x)


@pytest.mark.slow
def test_chamber_volume_grows_with_pressure(any_order_model):
    m = any_order_model
    s = m.equilibrium(m.initial_state(), 1e4)
    v0, v1 = m.observe(m.initial_state()).chamber_volume, m.observe(s).chamber_volume
    assert v1 > v0
    assert v1 == pytest.approx(m.config.geometry.depth * sum(loop_area(s.x, c, m.mesh.order) for c in m.mesh.chambers))


@pytest.mark.parametrize("change, message", [
    ({"solver.dt": -1.0}, "solver.dt"),
    ({"material.poisson": 0.5}, "material.poisson"),
    ({"material.law": "rubber"}, "material.law"),
    ({"limits.p_max": float("nan")}, "limits.p_max"),
    ({"geometry.wall": 0.01}, "geometry.wall"),
])
def test_bad_settings_are_refused_with_their_name(change, message):
    with pytest.raises(ConfigError, match=message):
        linear_finger().replace(**change)


def test_config_from_dict_names_unknown_and_mistyped_keys():
    with pytest.raises(ConfigError, match="solver.dtt"):
        FingerConfig.from_dict({"solver": {"dtt": 0.1}})
    with pytest.raises(ConfigError, match="solver.substeps"):
        FingerConfig.from_dict({"solver": {"substeps": "two"}})
    c = FingerConfig.from_dict({"solver": {"dt": 0.02}, "geometry": {"n_chambers": 5}})
    assert c.solver.dt == 0.02 and c.geometry.n_chambers == 5
    assert FingerConfig.from_dict(c.to_dict()) == c
