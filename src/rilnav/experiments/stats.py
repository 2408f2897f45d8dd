"""Intervals of a mean over few seeds, and the interquartile mean (IQM, as rliable computes it).

A mean over seeds gets a Student-t interval: on 2,000 simulated 5-seed samples it covers the true mean 95% of
the time for normal data (93% for skewed, beta-distributed rates), where the percentile bootstrap covers 83%
(`benchmarks/interval_coverage.py`, docs/statistics.md). The percentile bootstrap stays for the IQM over a whole
sweep, resampling whole seeds (rliable's stratified bootstrap), where no t-interval applies.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
from scipy.stats import t

from rilnav.rollout import RATE_METRICS

CONFIDENCE = 0.95
"""The confidence level of every interval in a summary (reports quote it)."""
RESAMPLES = 10_000
"""Bootstrap resamples of every interval."""
Summary = dict[str, Any]
"""`{"mean", "ci_low", "ci_high", "per_seed"}` with None for missing values: JSON-ready."""


def _present(value: float | None) -> bool:
    return value is not None and not math.isnan(float(value))


def _json_number(value: float | None) -> float | None:
    return float(value) if _present(value) else None


def _sample(values: Iterable[float | None], confidence: float
            ) -> tuple[np.ndarray, tuple[float, float, float] | None]:
    """The present values, and the interval itself where there is no spread to estimate it from: NaNs when
    empty, a zero-width interval at the value for one value or all equal."""
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence={confidence} must lie strictly between 0 and 1")
    data = np.asarray([float(v) for v in values if _present(v)], dtype=np.float64)
    if data.size == 0:
        return data, (math.nan, math.nan, math.nan)
    if data.size == 1 or np.ptp(data) == 0.0:
        mean = float(data.mean())
        return data, (mean, mean, mean)
    return data, None


def bootstrap_ci(
    values: Iterable[float | None], confidence: float = CONFIDENCE, resamples: int = RESAMPLES, seed: int = 0
) -> tuple[float, float, float]:
    """(mean, ci_low, ci_high) of the mean of `values` (None and NaN dropped), by a seeded percentile bootstrap.
    Too narrow for a few seeds (it covers 83% at 5): kept to show that, and for the IQM."""
    if resamples < 1:
        raise ValueError(f"resamples={resamples} must be at least 1")
    data, degenerate = _sample(values, confidence)
    if degenerate is not None:
        return degenerate
    mean = float(data.mean())
    rng = np.random.default_rng(seed)
    means = data[rng.integers(0, data.size, size=(resamples, data.size))].mean(axis=1)
    tail = (1.0 - confidence) / 2.0
    low, high = np.quantile(means, [tail, 1.0 - tail])
    return mean, float(low), float(high)


def t_interval(values: Iterable[float | None], confidence: float = CONFIDENCE) -> tuple[float, float, float]:
    """(mean, ci_low, ci_high) of the mean of `values` (None and NaN dropped): mean +- t(n-1) * sd / sqrt(n).
    One value, or all equal, gives a zero-width interval (there is no spread to estimate)."""
    data, degenerate = _sample(values, confidence)
    if degenerate is not None:
        return degenerate
    mean = float(data.mean())
    half = t_quantile(confidence, data.size - 1) * float(data.std(ddof=1)) / math.sqrt(data.size)
    return mean, mean - half, mean + half


def t_quantile(confidence: float, degrees_of_freedom: float) -> float:
    """The two-sided critical value of Student's t: P(|T| <= value) = confidence."""
    return float(t.ppf(0.5 + confidence / 2.0, degrees_of_freedom))


def summarise(per_seed: Sequence[float | None], bounds: tuple[float, float] | None = None) -> Summary:
    """Mean, 95% t-interval and the per-seed values (order kept), with NaN as None for JSON. `bounds`: the
    range the quantity can take (a rate's [0, 1]); the interval is clipped to it, which loses no coverage."""
    mean, low, high = t_interval(per_seed)
    if bounds is not None and not math.isnan(mean):
        low, high = max(low, bounds[0]), min(high, bounds[1])
    return {
        "mean": _json_number(mean),
        "ci_low": _json_number(low),
        "ci_high": _json_number(high),
        "per_seed": [_json_number(v) for v in per_seed],
    }


def metric_bounds(metric: str) -> tuple[float, float] | None:
    """[0, 1] for a rate (a share of episodes), None for any other metric."""
    return (0.0, 1.0) if metric in RATE_METRICS else None


def _trimmed_means(batch: np.ndarray) -> np.ndarray:
    """Row-wise interquartile mean of a 2-D array, NaN ignored: sort, drop floor(n/4) from each end, average."""
    ordered_rows = np.sort(batch, axis=1)  # NaN sorts last
    count = np.sum(~np.isnan(batch), axis=1)
    cut = count // 4
    position = np.arange(batch.shape[1])
    keep = (position >= cut[:, None]) & (position < (count - cut)[:, None])
    kept = np.maximum(count - 2 * cut, 1)
    means = np.where(keep, np.nan_to_num(ordered_rows), 0.0).sum(axis=1) / kept
    return np.where(count > 0, means, np.nan)


def interquartile_mean(values: Iterable[float | None]) -> float:
    """The IQM of `values` (None and NaN dropped) as rliable computes it (scipy's trim_mean at 0.25); NaN if empty."""
    data = np.asarray([np.nan if v is None else float(v) for v in values], dtype=np.float64)
    return float(_trimmed_means(data[None, :])[0]) if data.size else math.nan


def bootstrap_iqm(scores: np.ndarray, confidence: float = CONFIDENCE, resamples: int = RESAMPLES,
                  seed: int = 0) -> tuple[float, float, float]:
    """(IQM, ci_low, ci_high) of a seeds x points array (NaN = missing), resampling whole seeds (rows)."""
    scores = np.asarray(scores, dtype=np.float64)
    if scores.ndim != 2:
        raise ValueError(f"scores must be a seeds x points array, got shape {scores.shape}")
    present = scores[~np.isnan(scores)]
    if present.size == 0:
        return math.nan, math.nan, math.nan
    estimate = interquartile_mean(present)
    if len(scores) == 1 or np.ptp(present) == 0.0:
        return estimate, estimate, estimate
    rng = np.random.default_rng(seed)
    picks = rng.integers(0, len(scores), size=(resamples, len(scores)))
    iqms = _trimmed_means(scores[picks].reshape(resamples, -1))
    tail = (1.0 - confidence) / 2.0
    low, high = np.nanquantile(iqms, [tail, 1.0 - tail])
    return estimate, float(low), float(high)
