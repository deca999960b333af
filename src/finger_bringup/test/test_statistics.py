"""Bootstrap intervals over seeds and the significance of differences (scipy.stats.bootstrap)."""
import math

import numpy as np
import pytest

from finger_bringup.statistics import MIN_SEEDS, band, difference, mean_ci


def test_the_interval_holds_the_mean_and_is_no_wider_than_the_values():
    values = [0.31, 0.29, 0.35, 0.30, 0.33]
    e = mean_ci(values)
    assert e.n == 5 and e.mean == pytest.approx(np.mean(values))
    assert min(values) <= e.low < e.mean < e.high <= max(values)
    assert e.text(3).startswith("0.316 [")
    assert mean_ci(values) == e  # a fixed generator: the report recomputes to the same digits


def test_one_value_or_none_has_no_interval_and_nans_are_not_values():
    assert mean_ci([0.5]).text() == "0.500" and math.isnan(mean_ci([0.5]).low)
    assert mean_ci([]).n == 0 and mean_ci([]).text() == "—"
    assert mean_ci([1.0, float("nan"), 3.0]).n == 2
    same = mean_ci([0.2, 0.2, 0.2])
    assert same.low == same.high == same.mean == pytest.approx(0.2)


def test_separated_rows_differ_significantly_and_overlapping_ones_do_not():
    rng = np.random.default_rng(1)
    a, b = 1.0 + 0.05 * rng.standard_normal(5), 2.0 + 0.05 * rng.standard_normal(5)
    d = difference("a", a, "b", b)
    assert d.significant and d.estimate.high < 0 and d.verdict() == "a lower"
    c = 1.0 + 0.5 * rng.standard_normal(5)
    assert difference("a", a, "c", c).significant is False
    assert difference("a", a, "c", c).verdict() == "not significant"


def test_a_deterministic_row_on_one_side_resamples_only_the_other():
    d = difference("fmc", [0.30, 0.31, 0.29, 0.30, 0.32], "pi", [0.5])
    assert d.estimate.mean == pytest.approx(0.304 - 0.5)
    assert d.estimate.low < d.estimate.mean < d.estimate.high < 0 and d.significant
    d = difference("pi", [0.5], "fmc", [0.30, 0.31, 0.29, 0.30, 0.32])
    assert 0 < d.estimate.low < d.estimate.mean < d.estimate.high


def test_too_few_seeds_give_no_verdict():
    d = difference("a", [1.0] * (MIN_SEEDS - 1), "b", [2.0] * (MIN_SEEDS - 1))
    assert d.significant is None and "cannot tell" in d.verdict()


def test_the_band_of_training_curves_is_per_episode_and_cut_to_the_shortest():
    curves = [[-3.0, -2.0, -1.0, -0.5], [-2.8, -2.2, -0.9], [-3.2, -1.8, -1.1]]
    mean, low, high = band(curves)
    assert len(mean) == len(low) == len(high) == 3
    assert np.all(low <= mean) and np.all(mean <= high)
    assert mean[0] == pytest.approx(-3.0)
    one = band([[1.0, 2.0]])
    assert np.array_equal(one[0], one[1]) and np.array_equal(one[0], one[2])
