import numpy as np
import pytest

from adaptgrasp.metrics import bootstrap_ci, first_crossing, rolling_success, smooth, time_to_threshold


def test_rolling_success_hand_computed():
    steps, rates = rolling_success([10, 20, 30, 40, 50], [1, 0, 1, 1, 0], window=2)
    assert steps.tolist() == [10, 20, 30, 40, 50]
    assert rates.tolist() == [1.0, 0.5, 0.5, 1.0, 0.5]
    _, rates = rolling_success([1, 2, 3], [True, True, False], window=100)
    assert rates == pytest.approx([1.0, 1.0, 2 / 3])


def test_time_to_threshold_sustained_trace():
    steps = [0, 10, 20, 30, 40, 50, 60]
    values = [0.1, 0.96, 0.5, 0.95, 0.97, 0.99, 0.96]
    # from 30 on every value is >= 0.95; the trace reaches 30 + 20 = 50 and beyond
    assert time_to_threshold(steps, values, 0.95, sustain=20) == 30
    # a window of 30 from step 30 ends at 60, the last logged step: still inside the trace
    assert time_to_threshold(steps, values, 0.95, sustain=30) == 30
    # a window of 40 from 30 runs past the trace's end: never established
    assert time_to_threshold(steps, values, 0.95, sustain=40) is None
    assert first_crossing(steps, values, 0.95) == 10


def test_brief_touch_sets_first_crossing_but_not_sustained():
    steps = np.arange(0, 100, 10)
    values = [0.2, 0.5, 0.96, 0.6, 0.7, 0.8, 0.9, 0.94, 0.93, 0.9]
    assert first_crossing(steps, values, 0.95) == 20
    assert time_to_threshold(steps, values, 0.95, sustain=20) is None
    assert time_to_threshold(steps, values, 0.95, sustain=0) == 20  # W = 0: a single value suffices


def test_never_reaching_threshold():
    steps, values = [0, 1, 2], [0.1, 0.2, 0.3]
    assert first_crossing(steps, values, 0.95) is None
    assert time_to_threshold(steps, values, 0.95, sustain=1) is None
    assert time_to_threshold([], [], 0.5, sustain=0) is None


def test_metric_inputs_are_checked():
    with pytest.raises(ValueError, match="equal length"):
        first_crossing([0, 1], [0.5], 0.5)
    with pytest.raises(ValueError, match="non-decreasing"):
        time_to_threshold([1, 0], [1, 1], 0.5, 0)
    with pytest.raises(ValueError, match="sustain"):
        time_to_threshold([0, 1], [1, 1], 0.5, -1)
    with pytest.raises(ValueError, match="window"):
        rolling_success([0], [1], window=0)


def test_smooth_matches_tensorboard():
    # TensorBoard: last = last * w + (1 - w) * v; debiased by 1 - w^count
    values = [1.0, 2.0, 3.0]
    w = 0.6
    expected, last = [], 0.0
    for i, v in enumerate(values, start=1):
        last = last * w + (1 - w) * v
        expected.append(last / (1 - w**i))
    assert smooth(values, w) == pytest.approx(expected)
    assert smooth([5.0, 5.0, 5.0]) == pytest.approx([5.0, 5.0, 5.0])  # debiased: a constant stays constant
    assert smooth([1.0, 2.0], 0.0).tolist() == [1.0, 2.0]


def test_bootstrap_interval_covers_the_true_mean_at_about_the_nominal_rate():
    rng = np.random.default_rng(0)
    covered = 0
    trials = 300
    for t in range(trials):
        lo, hi = bootstrap_ci(rng.normal(1.0, 2.0, size=30), n_resamples=2000, seed=t)
        covered += lo <= 1.0 <= hi
    assert 0.90 <= covered / trials <= 0.98
    assert bootstrap_ci([0.7]) == (0.7, 0.7)
    assert all(np.isnan(bootstrap_ci([])))
