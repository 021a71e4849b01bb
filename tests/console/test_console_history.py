"""The live plots' rolling series: a minute kept, missing estimates dropped, never invented."""

from __future__ import annotations

import numpy as np

from console.history import RollingSeries


def test_samples_older_than_the_window_are_dropped():
    series = RollingSeries(("a", "b"), window_s=10.0)
    for t in range(30):
        series.add(float(t), {"a": t, "b": 2.0 * t})
    t, a, b = series.arrays()
    assert t[0] == 19.0 and t[-1] == 29.0
    np.testing.assert_array_equal(b, 2.0 * a)


def test_a_sample_with_a_missing_value_is_dropped_whole():
    series = RollingSeries(("a", "b"))
    assert series.add(0.0, {"a": 1.0, "b": 2.0})
    assert not series.add(1.0, {"a": None, "b": 2.0})
    assert not series.add(2.0, {"a": float("nan"), "b": 2.0})
    assert not series.add(3.0, {"a": 1.0})
    assert len(series) == 1
    assert all(np.isfinite(x).all() for x in series.arrays())


def test_times_relative_to_now_are_not_positive():
    series = RollingSeries(("a",))
    series.add(100.0, {"a": 1.0})
    series.add(101.5, {"a": 1.0})
    t, _ = series.arrays(relative_to=101.5)
    np.testing.assert_allclose(t, [-1.5, 0.0])
