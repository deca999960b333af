"""The selection objective: the error in excess of the feasibility oracle's, with the oracle's floors cached."""
from __future__ import annotations

import json

import pytest

from finger_sim.config import linear_finger
from fmc_controller import pi_controller
from trainer import objective
from trainer.objective import (CHATTER_DEG_PER_KPA, EXCESS_FLOOR_DEG, ValidationObjective, geometric_mean,
                               oracle_floors)

CONFIG = linear_finger().replace(mesh_nodes=150)


@pytest.mark.slow
def test_the_score_is_the_geometric_mean_of_the_excess_over_the_oracle(tmp_path):
    obj = ValidationObjective(CONFIG, (1000, 1003), cache=tmp_path)
    pi = pi_controller(1e4, 3.2e6, CONFIG.solver.dt)
    evaluation = obj.evaluate(pi)
    errors, chatter = evaluation.errors, evaluation.chatter
    assert all(e > f > 0 for e, f in zip(errors, obj.floors))  # a PI is never better than the floor here
    assert evaluation.excess == obj.excess(errors, chatter)
    assert len(chatter) == 2 and all(c > 0 for c in chatter)  # [kPa] the RMS pressure step after the first second
    assert obj.score(pi) == pytest.approx(geometric_mean([e - f + CHATTER_DEG_PER_KPA * c
                                                          for e, f, c in zip(errors, obj.floors, chatter)]))
    assert obj.excess([0.0, 1.0]) == [EXCESS_FLOOR_DEG, pytest.approx(max(1.0 - obj.floors[1], EXCESS_FLOOR_DEG))]
    assert obj.describe()["oracle_floors_deg"] == obj.floors
    assert obj.samples == 2 * 2 * 400  # two evaluations of two references: every sample counted


@pytest.mark.slow
def test_a_loop_that_cannot_beat_the_score_to_beat_stops_with_a_lower_bound(tmp_path):
    obj = ValidationObjective(CONFIG, (1000, 1003), cache=tmp_path)
    good, ringing = pi_controller(1e4, 3.2e6, CONFIG.solver.dt), pi_controller(1.6e5, 5e7, CONFIG.solver.dt)
    whole = obj.evaluate(ringing)
    assert obj.evaluate(ringing, beat=1e9) == whole  # side by side and never stopped: the same figures, bit for bit
    assert whole.stopped_after is None
    best = obj.evaluate(good).score
    assert best < whole.score
    before = obj.samples
    cut = obj.evaluate(ringing, beat=best)
    assert 0 < cut.stopped_after < 400 and obj.samples - before == 2 * cut.stopped_after  # its steps counted
    assert best < cut.score <= whole.score  # a bound that already loses, never above the whole figure
    assert all(c <= w for c, w in zip(cut.errors + cut.chatter, whole.errors + whole.chatter))


def test_the_rms_pressure_step_skips_the_start_and_is_in_kpa():
    assert objective.rms_step_kpa([0.0, 5000.0, 5000.0, 5100.0, 5000.0], skip=1) == pytest.approx(
        (2 * 100.0 ** 2 / 3) ** 0.5 / 1e3)
    assert objective.rms_step_kpa([0.0], skip=0) == 0.0


@pytest.mark.slow
def test_the_floors_are_computed_once_per_plant_and_a_damaged_cache_is_recomputed(tmp_path, monkeypatch):
    first = oracle_floors(CONFIG, (1003,), cache=tmp_path)
    cached = json.loads((tmp_path / "oracle_floors.json").read_text())
    assert list(cached.values())[0] == {"1003": first[0]}

    def no_oracle(*args, **kwargs):
        raise AssertionError("the cache was not used")

    import finger_sim.oracle

    monkeypatch.setattr(finger_sim.oracle, "follow", no_oracle)
    assert oracle_floors(CONFIG, (1003,), cache=tmp_path) == first
    with pytest.raises(AssertionError, match="cache was not used"):  # another plant is another key
        oracle_floors(CONFIG.replace(mesh_nodes=160), (1003,), cache=tmp_path)
    monkeypatch.undo()
    (tmp_path / "oracle_floors.json").write_text("{not json")
    assert oracle_floors(CONFIG, (1003,), cache=tmp_path) == first
    assert objective.fingerprint(CONFIG) in (tmp_path / "oracle_floors.json").read_text()


def test_given_floors_must_match_the_references():
    with pytest.raises(ValueError, match="1 oracle floors for 2 references"):
        ValidationObjective(CONFIG, (1000, 1003), floors=[0.1])
    with pytest.raises(ValueError, match="at least one reference"):
        ValidationObjective(CONFIG, (), floors=[])
