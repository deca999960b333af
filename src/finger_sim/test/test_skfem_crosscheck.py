"""finger_sim against an independent scikit-fem + spsolve implementation (benchmarks/skfem_finger.py)."""
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("skfem")

BENCH = Path(__file__).resolve().parents[3] / "benchmarks"
if not (BENCH / "skfem_finger.py").is_file():
    pytest.skip(f"no {BENCH / 'skfem_finger.py'} (installed package outside the repository)", allow_module_level=True)
if str(BENCH) not in sys.path:
    sys.path.insert(0, str(BENCH))

import skfem_finger  # noqa: E402

from finger_sim.sim import FingerSim  # noqa: E402
from finger_sim.config import linear_finger  # noqa: E402


@pytest.mark.parametrize("mode", ["newton", "linearized"])
@pytest.mark.parametrize("law", ["neo_hookean", "corotational"])
def test_tip_angle_matches_skfem(law, mode):
    # 40 kPa is past the default limits.p_max (25 kPa): raise the limit so the ramp is not clamped
    cfg = linear_finger().replace(**{"mesh_nodes": 300, "material.law": law, "solver.mode": mode,
                                    "limits.p_max": 50e3})
    ours = FingerSim(cfg)
    ref = skfem_finger.SkfemFinger(ours.model)
    n = 30
    ours_angles, ref_angles = [], []
    for k in range(n):
        p = 40e3 * (k + 1) / n
        ours_angles.append(ours.step(p).observation.tip_angle)
        ref_angles.append(ref.step(p))
        if mode == "newton":
            assert ours.last.newton_iterations == ref.iterations
    ours_angles, ref_angles = np.array(ours_angles), np.array(ref_angles)
    assert ours_angles[-1] > 0.3  # the finger really bends
    np.testing.assert_allclose(ours_angles, ref_angles, rtol=0, atol=1e-8)
    np.testing.assert_allclose(ours.state.x, ref.positions(), rtol=0, atol=1e-10)


@pytest.mark.parametrize("law, pressure", [("neo_hookean", 5e3), ("neo_hookean", 12.5e3), ("corotational", 5e3)])
def test_quadratic_static_angle_matches_skfem_p2(law, pressure):
    """Our 6-node triangles against scikit-fem's ElementTriP2 (quadrature order 4, the curved-wall
    area by Gauss quadrature) on the same mesh, contact off: the same static tip angle."""
    import skfem_p2

    from finger_sim.materials import lame
    from finger_sim.model import FingerModel

    cfg = linear_finger().replace(**{"mesh_order": 2, "mesh_nodes": 1100, "material.law": law})
    ours = FingerModel(cfg)
    m, mat = ours.mesh, cfg.material
    soft = lame(mat.young, mat.poisson)
    stiff = lame(mat.young * mat.limiting_stiffness_ratio, mat.limiting_poisson)
    ref = skfem_p2.SkfemP2Finger(m.nodes, m.connectivity, m.region, m.chambers, m.clamped, [soft[0], stiff[0]],
                                 [soft[1], stiff[1]], cfg.geometry.depth, law=law,
                                 tip_nodes=(m.tip_face[0], m.tip_face[-1]))
    theta_ref, _ = ref.static_angle(pressure)
    s = ours.initial_state()
    for p in np.arange(1.25e3, pressure + 1.0, 1.25e3):
        s = ours.equilibrium(s, p)
    assert ours.observe(s).tip_angle == pytest.approx(theta_ref, abs=1e-8)
