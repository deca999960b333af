"""Reference trajectories: the test reference's shape, the training family's range and
determinism, CSV input and its error messages, specs and previews."""
import json

import numpy as np
import pytest

from finger_sim import reference as ref
from finger_sim.config import linear_finger

T = np.arange(0.0, 20.0 + 1e-9, 0.01)          # 10 ms grid over the 20 s episodes
TRAINING_SEEDS = range(200)


def _rate(traj, t0, t1, h=1e-4):
    t = np.arange(t0 + h, t1 - h, 0.005)
    return np.abs((traj(t + h) - traj(t - h)) / (2 * h))


@pytest.fixture(scope="module")
def test_traj():
    return ref.test_trajectory()


@pytest.fixture(scope="module")
def stress():
    return ref.stress_trajectory()


# ----------------------------------------------------------------------------- the test trajectory

def test_test_trajectory_starts_at_rest_and_stays_in_the_training_range(test_traj):
    assert test_traj.duration == 20.0 and round(test_traj.duration / ref.DT) == 400
    assert test_traj.name == "test" and test_traj.kind == "test"
    assert test_traj(0.0) == 0.0 and test_traj(0.2) == 0.0          # the finger's rest angle, held
    v = test_traj(T[T >= 1.0])
    assert v.min() >= ref.TRAINING_LOW and v.max() <= ref.TRAINING_HIGH
    assert test_traj(25.0) == test_traj(20.0) and test_traj(-1.0) == test_traj(0.0)   # ends held


def test_test_trajectory_is_c1_and_its_rates_are_the_stated_ones(test_traj):
    fine = np.linspace(0.0, 20.0, 200_001)
    v = test_traj(fine)
    rate = np.diff(v) / np.diff(fine)
    assert np.abs(np.diff(rate)).max() < 1e-3                        # no slope jump anywhere (C1)
    assert np.abs(rate).max() == pytest.approx(0.432, abs=2e-3)      # the multisine's peak
    assert np.abs(rate[fine[:-1] < 9.9]).max() == pytest.approx(0.30, abs=1e-6)   # the ramps
    assert test_traj(3.5) == pytest.approx(0.60) and test_traj(9.8) == pytest.approx(0.78)
    assert test_traj(19.5) == pytest.approx(0.18)
    assert _rate(test_traj, 1.0, 2.5) == pytest.approx(0.25, abs=1e-6)   # a constant-rate ramp


def test_test_trajectory_describe_names_its_parts(test_traj):
    d = test_traj.describe()
    json.dumps(d)
    assert d["kind"] == "test" and d["spec"] == {"kind": "test"} and d["duration"] == 20.0
    assert len(d["rate_changes"]) == len(ref.TEST_RATE_CHANGES) and len(d["multisine"]["tones"]) == 2
    assert d["initial"] == 0.0 and d["range"][1] == pytest.approx(1.066, abs=1e-3)


@pytest.mark.slow
def test_the_oracle_follows_the_test_trajectory_to_a_hundredth_of_a_degree(test_traj):
    from finger_sim import FingerModel
    from finger_sim.oracle import follow, followability

    f = followability(follow(FingerModel(linear_finger()), test_traj, 401))
    assert f["followable"] and f["max_after_deg"] <= 0.01 and f["saturated_spans_s"] == []


# ----------------------------------------------------------------------------- the stress trajectory

def test_stress_trajectory_length_start_and_range(stress):
    assert stress.duration == 20.0 and stress.name == "stress"
    assert stress(0.0) == pytest.approx(0.15)
    v = stress(T)
    assert v.min() >= 0.15 - 1e-12 and v.max() <= 1.3
    assert stress(25.0) == stress(20.0) and stress(-1.0) == stress(0.0)


def test_stress_trajectory_is_continuous_and_c1(stress):
    for t0, *_ in ref.STRESS_SEGMENTS[1:]:
        left, right = stress(t0 - 1e-9), stress(t0 + 1e-9)
        assert abs(left - right) < 1e-7, t0
        h = 1e-5   # one-sided slopes at each junction: all zero (C1 everywhere)
        assert abs(stress(t0) - stress(t0 - h)) / h < 1e-3, t0
        assert abs(stress(t0 + h) - stress(t0)) / h < 1e-3, t0
    assert ref.STRESS_SEGMENTS[0][0] == 0.0 and ref.STRESS_SEGMENTS[-1][1] == 20.0
    assert all(a[1] == b[0] for a, b in zip(ref.STRESS_SEGMENTS, ref.STRESS_SEGMENTS[1:]))


def test_stress_trajectory_has_slow_and_rapid_parts(stress):
    assert _rate(stress, 4.0, 6.0).max() < 1e-9                 # plateau
    assert _rate(stress, 0.0, 10.0).max() < 0.45                # slow rise, plateau, slow sine
    assert _rate(stress, 10.0, 12.0).max() == pytest.approx(0.15 * 2 * np.pi * 0.5, rel=1e-3)
    assert _rate(stress, 12.0, 15.0).max() == pytest.approx(0.15 * 2 * np.pi * 1.0, rel=1e-3)
    assert _rate(stress, 15.0, 17.0).max() > 2.0                # fast smooth steps
    assert _rate(stress, 17.0, 20.0).max() < 0.65               # slow return
    assert stress(8.0) == pytest.approx(0.50) and stress(12.5) == pytest.approx(0.60)
    assert stress(13.0) == pytest.approx(0.90) and stress(14.5) == pytest.approx(0.60)


def test_stress_trajectory_describe_lists_its_segments(stress):
    d = stress.describe()
    json.dumps(d)
    assert d["kind"] == "stress" and d["spec"] == {"kind": "stress"} and d["duration"] == 20.0
    assert len(d["segments"]) == len(ref.STRESS_SEGMENTS)
    assert d["range"][0] == pytest.approx(0.15) and d["range"][1] == pytest.approx(1.10)
    assert ref.trajectory_from_spec("stress").describe() == d


# ----------------------------------------------------------------------------- the training family

@pytest.fixture(scope="module")
def training():
    return [ref.random_training(s) for s in TRAINING_SEEDS]


def test_random_training_is_deterministic_and_seeds_differ():
    a, b, c = ref.random_training(7), ref.random_training(7), ref.random_training(8)
    assert np.array_equal(a(T), b(T)) and a.describe() == b.describe()
    assert not np.allclose(a(T), c(T))
    r1, r2 = ref.smoothed_random(seed=3), ref.smoothed_random(seed=3)
    assert np.array_equal(r1(T), r2(T)) and not np.allclose(r1(T), ref.smoothed_random(seed=4)(T))


def test_random_training_stays_in_range_and_uses_every_kind(training):
    kinds = set()
    for traj in training:
        assert traj.duration == 20.0
        v = traj(T)
        assert v.min() >= ref.TRAINING_LOW and v.max() <= ref.TRAINING_HIGH, traj.describe()["drawn"]
        kinds.add(traj.kind)
    assert kinds == set(ref.TRAINING_KINDS)
    for traj in training[:20]:                       # the concrete draw rebuilds the same values
        assert np.array_equal(ref.trajectory_from_spec(traj.describe()["drawn"])(T), traj(T))
    low, high = 0.3, 0.6
    for s in range(40):
        v = ref.random_training(s, duration=5.0, low=low, high=high)(T)
        assert v.min() >= low and v.max() <= high


def test_training_trajectories_are_not_the_test_trajectory(training, test_traj):
    grid = np.arange(400) * ref.DT
    target = test_traj(grid)
    for traj in training:
        assert traj.kind not in ("test", "stress")
        assert np.abs(traj(grid) - target).max() > 0.1
    assert len({tuple(np.round(t(grid), 12)) for t in training}) == len(training)


def test_training_kinds_have_their_shapes():
    s = ref.sine(amplitude=0.2, offset=0.7, frequency=0.5, phase=0.0, duration=10.0)
    assert s(0.5) == pytest.approx(0.9) and s(1.5) == pytest.approx(0.5) and s(30.0) == s(10.0)
    c = ref.chirp(f0=0.1, f1=1.0, amplitude=0.2, offset=0.7, duration=10.0)
    late, early = _rate(c, 9.0, 10.0).max(), _rate(c, 0.0, 1.0).max()
    assert late > 5 * early and c(T).max() <= 0.9 + 1e-12
    st = ref.smooth_steps(levels=[0.2, 1.0, 0.5], hold=1.0, transition=0.5)
    assert st.duration == 4.0
    assert st(0.9) == 0.2 and st(1.25) == pytest.approx(0.6) and st(2.0) == 1.0 and st(4.0) == 0.5
    assert _rate(st, 0.0, 4.0).max() == pytest.approx(np.pi / 2 * 0.8 / 0.5, rel=1e-3)
    st2 = ref.smooth_steps(levels=[0.2, 1.0], hold=[0.5, 2.0], transition=0.2, duration=10.0)
    assert st2.duration == 10.0 and st2(9.0) == 1.0
    r = ref.smoothed_random(seed=1, correlation_time=0.5, low=0.1, high=0.3, duration=20.0)
    v = r(T)
    assert v.min() >= 0.1 and v.max() <= 0.3 and v.std() > 0.02
    assert _rate(r, 0.0, 20.0).max() < 10 * 0.2 / 0.5          # smooth, no jumps
    k = ref.constant(0.4, duration=3.0)
    assert k(1.0) == 0.4 and k(np.zeros((2, 3))).shape == (2, 3)


def test_scalar_in_float_out_and_array_in_array_out():
    tr = ref.sine()
    assert isinstance(tr(1.0), float) and isinstance(tr(np.float64(1.0)), float)
    out = tr(np.array([0.0, 1.0, 2.0]))
    assert isinstance(out, np.ndarray) and out.shape == (3,)
    with pytest.raises(ValueError, match="finite"):
        tr(float("nan"))


# ----------------------------------------------------------------------------- CSV

def test_csv_round_trip_and_degrees(tmp_path, test_traj):
    grid = np.arange(401) * ref.DT
    p = tmp_path / "ref.csv"
    p.write_text("# exported from the test trajectory\ntime,angle,extra\n"
                 + "".join(f"{float(t)!r},{float(a)!r},x\n" for t, a in zip(grid, test_traj(grid))))
    tr = ref.CsvTrajectory(p)
    assert tr.duration == pytest.approx(20.0) and tr.name == "csv:ref.csv"
    assert np.allclose(tr(grid), test_traj(grid), atol=1e-15)
    assert tr(0.025) == pytest.approx(0.5 * (test_traj(0.0) + test_traj(0.05)))   # linear interpolation
    assert tr(100.0) == test_traj(20.0)
    d = tr.describe()
    json.dumps(d)
    assert d["rows"] == 401 and d["column"] == "angle" and len(d["sha256"]) == 64
    again = ref.trajectory_from_spec(d["spec"])
    assert np.array_equal(again(grid), tr(grid))

    q = tmp_path / "deg.csv"
    q.write_text("time, angle_deg\n1.0, 0\n\n3.0, 90\n")
    tq = ref.CsvTrajectory(q)
    assert tq(0.0) == 0.0 and tq(2.0) == pytest.approx(np.pi / 4) and tq(9.0) == pytest.approx(np.pi / 2)
    assert ref.trajectory_from_spec(str(q))(3.0) == pytest.approx(np.pi / 2)


@pytest.mark.parametrize("body, expect", [
    ("angle\n0,1\n1,2\n", "no 'time' column"),
    ("time,theta\n0,1\n1,2\n", "no 'angle'"),
    ("time,angle,angle_deg\n0,1,1\n1,2,2\n", "both 'angle' and 'angle_deg'"),
    ("time,angle\n0,0.1\n0.5,abc\n", "row 3, column 'angle': 'abc' is not a number"),
    ("time,angle\n0,0.1\nx,0.2\n", "row 3, column 'time': 'x' is not a number"),
    ("time,angle\n0,0.1\n0.5,nan\n", "row 3, column 'angle': 'nan' is not finite"),
    ("time,angle\n0,0.1\n0.5\n", "row 3, column 'angle': missing value"),
    ("time,angle\n0,0.1\n1,0.2\n1,0.3\n", "row 4, column 'time': 1 is not greater"),
    ("time,angle\n0,0.1\n2,0.2\n1,0.3\n", "row 4, column 'time': 1 is not greater"),
    ("time,angle\n-1,0.1\n1,0.2\n", "row 2, column 'time': -1 is negative"),
    ("time,angle\n0,0.1\n", "needs at least 2 data rows, found 1"),
    ("", "empty"),
])
def test_csv_errors_name_the_file_and_the_problem(tmp_path, body, expect):
    p = tmp_path / "bad.csv"
    p.write_text(body)
    with pytest.raises(ValueError) as e:
        ref.CsvTrajectory(p)
    msg = str(e.value)
    assert str(p) in msg and expect in msg and "\n" not in msg


def test_csv_missing_file_names_it(tmp_path):
    p = tmp_path / "nowhere.csv"
    with pytest.raises(ValueError, match="file not found") as e:
        ref.CsvTrajectory(p)
    assert str(p) in str(e.value)
    with pytest.raises(ValueError, match="cannot read"):
        ref.CsvTrajectory(tmp_path)                    # a folder


# ----------------------------------------------------------------------------- specs

@pytest.mark.parametrize("spec", [
    "test", {"kind": "test"}, "sine", {"kind": "sine", "amplitude": 0.3, "offset": 0.6, "frequency": 0.4},
    {"kind": "chirp", "f0": 0.1, "f1": 0.8}, {"kind": "smooth_steps", "levels": [0.2, 0.9], "hold": 1},
    {"kind": "smoothed_random", "seed": 5, "correlation_time": 0.7}, {"kind": "random", "seed": 3},
    {"kind": "constant", "value": 0.3}, "{kind: sine, amplitude: 0.25, frequency: 0.3}",
    '{"kind": "random", "seed": 11, "duration": 10}', "kind: smooth_steps\nlevels: [0.3, 0.6]\n",
])
def test_spec_builds_and_describe_rebuilds(spec):
    tr = ref.trajectory_from_spec(spec)
    d = tr.describe()
    json.dumps(d)
    again = ref.trajectory_from_spec(d["spec"])
    assert np.array_equal(again(T), tr(T)) and again.name == tr.name and again.duration == tr.duration


def test_spec_values_arrive():
    tr = ref.trajectory_from_spec("{kind: sine, amplitude: 0.25, offset: 0.5, frequency: 0.5, duration: 4}")
    assert tr.duration == 4.0 and tr(0.5) == pytest.approx(0.75)
    rnd = ref.trajectory_from_spec({"kind": "random", "seed": 3})
    assert np.array_equal(rnd(T), ref.random_training(3)(T))
    assert ref.trajectory_from_spec("test").describe() == ref.test_trajectory().describe()


@pytest.mark.parametrize("spec, expect", [
    ({"kind": "sin"}, "unknown kind 'sin'"),
    ("wobble", "'wobble' is neither a known kind"),
    ({"amplitude": 0.3}, "no 'kind'"),
    ({"kind": "sine", "amplitud": 0.3}, "unknown parameter 'amplitud'"),
    ({"kind": "test", "seed": 1}, "unknown parameter 'seed'"),
    ({"kind": "sine", "frequency": "fast"}, "parameter 'frequency' must be a number"),
    ({"kind": "sine", "frequency": -1}, "parameter 'frequency' must be >= 0"),
    ({"kind": "sine", "duration": 0}, "parameter 'duration' must be > 0"),
    ({"kind": "sine", "amplitude": True}, "parameter 'amplitude' must be a number"),
    ({"kind": "random", "seed": -1}, "parameter 'seed' must be a non-negative integer"),
    ({"kind": "random", "seed": 1.5}, "parameter 'seed'"),
    ({"kind": "random"}, "missing parameter 'seed'"),
    ({"kind": "random", "seed": 1, "low": 1.0, "high": 0.5}, "parameter 'high' must be > low"),
    ({"kind": "smooth_steps", "levels": []}, "parameter 'levels' needs at least 1"),
    ({"kind": "smooth_steps", "levels": [0.1, "x"]}, "parameter 'levels[1]' must be a number"),
    ({"kind": "smooth_steps", "levels": [0.1, 0.2], "hold": [1.0]}, "parameter 'hold' needs one value per level"),
    ({"kind": "smooth_steps", "transition": 0}, "parameter 'transition' must be > 0"),
    ({"kind": "smoothed_random", "correlation_time": -2}, "parameter 'correlation_time'"),
    ({"kind": "csv"}, "missing parameter 'path'"),
    ({"kind": "csv", "path": 3}, "parameter 'path' must be a string"),
    ({"kind": "csv", "path": "/nonexistent/ref.csv"}, "/nonexistent/ref.csv"),
    ("{kind: sine, amplitude: [", "cannot parse"),
    (42, "expected a dict or a string"),
])
def test_spec_errors_name_the_kind_and_parameter(spec, expect):
    with pytest.raises(ValueError) as e:
        ref.trajectory_from_spec(spec)
    assert expect in str(e.value) and "\n" not in str(e.value)


# ----------------------------------------------------------------------------- preview

def test_preview(test_traj, stress):
    p = ref.preview(stress, 12.0, ref.DT, 5)
    assert p.shape == (5,)
    assert np.allclose(p, 0.75 + 0.15 * np.cos(2 * np.pi * 1.0 * np.arange(5) * 0.05))
    assert np.array_equal(ref.preview(test_traj, 19.9, 0.05, 4), test_traj(19.9 + 0.05 * np.arange(4)))
    assert np.all(ref.preview(test_traj, 19.9, 0.05, 4)[2:] == test_traj(20.0))       # held past the end
    big = ref.preview(test_traj, 0.0, ref.DT, 400)
    assert np.array_equal(big, test_traj(np.arange(400) * ref.DT))
    assert ref.preview(test_traj, 0.0, 0.05, 0).shape == (0,)
    for bad in ({"n": -1}, {"n": 2.5}, {"dt": 0.0}):
        args = {"t0": 0.0, "dt": 0.05, "n": 3} | bad
        with pytest.raises(ValueError):
            ref.preview(test_traj, **args)
