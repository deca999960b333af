"""The reduced-order finger against the full model it is built from."""
import numpy as np
import pytest

from finger_sim import FingerConfig, FingerModel, FingerSim
from finger_sim.config import linear_finger
from finger_sim.rom import (RomError, ReducedFinger, build_rom, compare, load_rom, pod_basis, point_gradients,
                            shipped_rom, training_pressures, validation_history)

P_MAX = 10e3


@pytest.fixture(scope="module")
def full():
    cfg = linear_finger().replace(**{"mesh_order": 2, "mesh_nodes": 1100, "contact.enabled": True,
                                    "limits.p_max": P_MAX})
    return FingerModel(cfg)


@pytest.fixture(scope="module")
def rom(full):
    histories = training_pressures(P_MAX, 0.05)
    return build_rom(full, modes=30, tolerance=1e-3, histories=[h[::2] for h in histories], max_snapshots=80)


@pytest.mark.slow  # 65 s, and 85 s for its module's fixtures: a quadratic finger with contact and a reduced model built from it, the physics under test
def test_reduced_forces_equal_the_projected_full_ones(full, rom):
    """With every quadrature point (weight 1) the reduced internal force is Phi^T g(X + Phi q) exactly;
    the contact gradient and the chamber area are exact on the reconstructed positions."""
    every = ReducedFinger(full, rom.phi, *point_gradients(full, rom.phi))
    q = rom.to_q(full.equilibrium(full.initial_state(), 8e3).x)
    x = rom.to_x(q)
    free = full.pattern.dof_of_free
    g = full.internal_force(x)[0]
    np.testing.assert_allclose(every._internal(q)[0], rom.phi.T @ g.ravel()[free], rtol=0,
                               atol=1e-9 * np.abs(rom.phi.T @ g.ravel()[free]).max())
    gc = np.zeros_like(x)
    full.add_contact(x, gc, None)
    assert np.abs(gc).max() > 0  # the walls touch at 8 kPa
    np.testing.assert_allclose(rom._contact(q)[1], rom.phi.T @ gc.ravel()[free], rtol=0, atol=1e-9 * np.abs(gc).max())
    assert rom._area(q) == pytest.approx(full.chamber_area(x), rel=1e-12)
    np.testing.assert_allclose(rom.phi.T @ (full.mass_free[:, None] * rom.phi), np.eye(rom.modes), atol=1e-12)


@pytest.mark.slow  # with the module's reduced model to build: 21-85 s
def test_the_cubature_is_sparse_and_the_reduced_model_follows_the_full_one(full, rom):
    assert rom.report.cubature_points < 0.2 * rom.report.quadrature_points
    check = compare(full, rom, validation_history(P_MAX, 0.05, 120))
    # about 1 % of the angle range on average; the largest differences are the first steps after a jump
    assert check["mean_deg"] < 0.02 * check["range_deg"] and check["max_deg"] < 0.08 * check["range_deg"], check


@pytest.mark.slow  # with the module's reduced model to build: 21-85 s
def test_walls_never_cross_in_the_reduced_model(rom):
    sim = FingerSim(model=rom)
    for _ in range(30):
        r = sim.step(P_MAX)
        assert r.observation.min_gap > 0
    assert r.observation.contact_force > 0


@pytest.mark.slow  # with the module's reduced model to build: 21-85 s
def test_a_saved_rom_runs_bit_for_bit_and_through_the_settings(full, rom, tmp_path):
    path = tmp_path / "rom.npz"
    rom.save(path)
    again = load_rom(path, full)
    history = validation_history(P_MAX, 0.05, 20)
    a, b = FingerSim(model=rom), FingerSim(model=again)
    for p in history:
        assert np.array_equal(a.step(p).state.x, b.step(p).state.x)
    sim = FingerSim(full.config.replace(rom_file=str(path)))
    assert isinstance(sim.model, ReducedFinger) and sim.model.modes == rom.modes


@pytest.mark.slow  # with the module's reduced model to build: 21-85 s
def test_a_rom_of_another_model_or_a_damaged_file_is_refused(full, rom, tmp_path):
    path = tmp_path / "rom.npz"
    rom.save(path)
    other = FingerModel(full.config.replace(**{"material.young": 0.6e6}), mesh=full.mesh)
    with pytest.raises(RomError, match="another full model"):
        load_rom(path, other)
    data = dict(np.load(path))
    data["w"] = data["w"] * 1.01
    np.savez(tmp_path / "bad.npz", **data)
    with pytest.raises(RomError, match="sha256"):
        load_rom(tmp_path / "bad.npz", full)
    (tmp_path / "junk.npz").write_text("junk")
    with pytest.raises(RomError, match="junk.npz"):
        load_rom(tmp_path / "junk.npz", full)


def test_bad_rom_settings_are_one_line_errors(full):
    with pytest.raises(RomError, match="modes"):
        build_rom(full, modes=0)
    U = np.zeros((3, full.pattern.n_free))
    with pytest.raises(RomError, match="at most 3 modes"):
        pod_basis(full, U, 5)


def test_the_shipped_reduced_model_fits_its_settings():
    """The committed reduced model of the 8k-node physical finger loads against the settings beside
    it: a change of any default that changes that full model would make it refuse to load."""
    import yaml

    from finger_sim.rom import SHIPPED

    settings = yaml.safe_load((SHIPPED / "p2_8k_contact_sdirk2x2.yaml").read_text())
    cfg = FingerConfig.from_dict(settings).replace(rom_file=str(SHIPPED / "p2_8k_contact_sdirk2x2.npz"))
    sim = FingerSim(cfg)
    assert isinstance(sim.model, ReducedFinger) and sim.model.modes == 30
    for _ in range(10):
        r = sim.step(8e3)
    assert r.observation.contact_force > 0 and r.observation.min_gap > 0


def test_the_default_finger_is_the_shipped_reduced_model_and_auto_falls_back_to_the_full_one():
    """FingerConfig() is the physical finger, run by its shipped reduced model ('auto'); the time
    stepping may differ from the file's (the basis and cubature do not depend on it); any change to
    what is simulated makes 'auto' run the full model, and '' always does."""
    default = FingerSim(FingerConfig()).model
    assert isinstance(default, ReducedFinger) and "reduced model" in default.description
    finer = FingerSim(FingerConfig().replace(**{"solver.substeps": 4})).model
    assert isinstance(finer, ReducedFinger)
    assert type(FingerSim(FingerConfig().replace(rom_file="")).model) is FingerModel
    stiffer = FingerConfig().replace(**{"material.young": 0.6e6})
    assert type(FingerSim(stiffer).model) is FingerModel
    with pytest.raises(RomError, match="another full model"):
        FingerSim(stiffer.replace(rom_file=str(shipped_rom(default.full))))


@pytest.mark.parametrize("scheme", ["sdirk2", "euler"])
def test_the_reused_tangent_converges_to_the_fresh_tangent_s_answer(scheme):
    """Newton on the tangent at a stage's start (the default) stops at the same residual as Newton
    with a fresh tangent at every iterate: along steps to p_max and back, with error control, the
    two agree to well within the Newton tolerance's effect, and each stage still converges."""
    thetas = {}
    for reuse in (True, False):
        sim = FingerSim(FingerConfig().replace(**{"solver.scheme": scheme, "solver.newton_share": 0.0}))
        sim.model.reuse_tangent = reuse
        theta = []
        for p in [P_MAX] * 6 + [0.3 * P_MAX] * 4 + [0.7 * P_MAX] * 4:
            r = sim.step(p)
            assert r.newton_iterations > 0
            theta.append(r.observation.tip_angle)
        thetas[reuse] = np.degrees(theta)
    assert np.abs(thetas[True] - thetas[False]).max() < 1e-3  # [deg]; the fresh tangent's own answer moves this much with rtol
    assert np.ptp(thetas[True]) > 30.0  # the history really bends the finger
