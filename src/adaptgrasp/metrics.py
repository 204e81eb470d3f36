"""The paper's learning metrics (Sec. 7.5) as pure functions over (step, value) traces.

- `rolling_success`: S(n), the success rate of the last `window` finished episodes at every episode end;
- `time_to_threshold`: N_tau of Eq. time_to_threshold, the first step from which the trace stays >= tau for
  `sustain` steps;
- `first_crossing`: N_first, the first step at which the trace reaches tau;
- `smooth`: TensorBoard's exponential smoothing (the "S_final smoothed" column of the summary table);
- `bootstrap_ci`: a percentile bootstrap interval of the mean across seeds.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np


def _trace(steps, values) -> tuple[np.ndarray, np.ndarray]:
    steps, values = np.asarray(steps, dtype=np.float64), np.asarray(values, dtype=np.float64)
    if steps.ndim != 1 or steps.shape != values.shape:
        raise ValueError(f"steps and values must be 1-D and of equal length, got {steps.shape} and {values.shape}")
    if np.any(np.diff(steps) < 0):
        raise ValueError("steps must be non-decreasing")
    return steps, values


def rolling_success(episode_end_steps: Sequence[float], successes: Sequence[bool | float],
                    window: int = 100) -> tuple[np.ndarray, np.ndarray]:
    """S(n): at each episode end, the mean success of the last `window` episodes (fewer at the start).

    Returns (steps, rates), one entry per episode, in the order given."""
    if not isinstance(window, int) or window < 1:
        raise ValueError(f"window must be an integer >= 1, got {window!r}")
    steps, outcomes = _trace(episode_end_steps, np.asarray(successes, dtype=np.float64))
    cumulative = np.concatenate([[0.0], np.cumsum(outcomes)])
    index = np.arange(1, len(outcomes) + 1)
    start = np.maximum(index - window, 0)
    return steps, (cumulative[index] - cumulative[start]) / (index - start)


def time_to_threshold(steps: Sequence[float], values: Sequence[float], tau: float, sustain: float) -> float | None:
    """N_tau: the first logged step n such that every logged value with step in [n, n + sustain] is >= tau and
    the trace extends to n + sustain. None if there is no such step."""
    if sustain < 0:
        raise ValueError(f"sustain must be >= 0, got {sustain}")
    steps, values = _trace(steps, values)
    if len(steps) == 0 or steps[-1] - steps[0] < sustain:
        return None
    below = values < tau
    # next_below[i]: index of the first value below tau at or after i (len when none)
    next_below = np.full(len(values) + 1, len(values))
    for i in range(len(values) - 1, -1, -1):
        next_below[i] = i if below[i] else next_below[i + 1]
    for i, n in enumerate(steps):
        if n + sustain > steps[-1]:
            return None
        if below[i]:
            continue
        j = next_below[i]
        if j == len(values) or steps[j] > n + sustain:
            return float(n)
    return None


def first_crossing(steps: Sequence[float], values: Sequence[float], tau: float) -> float | None:
    """N_first: the first logged step whose value is >= tau; None if the trace never reaches tau."""
    steps, values = _trace(steps, values)
    hits = np.flatnonzero(values >= tau)
    return float(steps[hits[0]]) if len(hits) else None


def smooth(values: Sequence[float], weight: float = 0.6) -> np.ndarray:
    """TensorBoard's exponential moving average with debiasing (its 'Smoothing' slider at `weight`)."""
    if not 0.0 <= weight < 1.0:
        raise ValueError(f"weight must lie in [0, 1), got {weight}")
    values = np.asarray(values, dtype=np.float64)
    out = np.empty_like(values)
    last, count = 0.0, 0
    for i, v in enumerate(values):
        if not math.isfinite(v):
            out[i] = v
            continue
        count += 1
        last = last * weight + (1 - weight) * v
        out[i] = last / (1 - weight ** count)
    return out


def bootstrap_ci(samples: Sequence[float], confidence: float = 0.95, n_resamples: int = 10_000,
                 seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean. A single sample gives (x, x); no samples give (nan, nan)."""
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence}")
    x = np.asarray([s for s in samples if s is not None and math.isfinite(s)], dtype=np.float64)
    if len(x) == 0:
        return math.nan, math.nan
    rng = np.random.default_rng(seed)
    means = x[rng.integers(len(x), size=(n_resamples, len(x)))].mean(axis=1)
    alpha = (1.0 - confidence) / 2
    return float(np.quantile(means, alpha)), float(np.quantile(means, 1 - alpha))
