"""Paired comparisons of two policies that played the same test maps on the same training seeds: the difference
with an interval and a verdict, the probability of improvement, and the smallest difference a design detects.

Every policy of a comparison plays the same M maps on each of S seeds, so a per-map score difference
d[s, m] = a[s, m] - b[s, m] is a seeds x maps table, and the design is crossed: map m is the same map on every
seed. The model is two-way random effects, d = mu + seed effect + map effect + noise, which generalises over
both training seeds and maps. Its grand mean estimates mu with variance (MS_seed + MS_map - MS_residual) / (S M)
from the table's mean squares, and the interval is Student's t with Satterthwaite's degrees of freedom. (A
nested bootstrap, maps resampled independently within each seed, would ignore that the maps are shared, and a
percentile bootstrap over 5 seeds is too narrow: docs/statistics.md.) Time to goal exists only where an episode
succeeded, so its difference is taken per seed over the maps both policies solved, with a t-interval over seeds.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np
from scipy.stats import t

from rilnav.experiments.stats import CONFIDENCE, t_interval, t_quantile
from rilnav.rollout import HIGHER_IS_BETTER, EpisodeOutcomes

BETTER, WORSE, UNCLEAR, ONE_SEED = "better", "worse", "not distinguishable", "one seed"
"""The verdicts of a paired comparison (ONE_SEED: no spread over seeds to test against)."""
PAIRED_METRICS = ("success_rate", "collision_rate", "average_reward", "time_to_goal_steps")
"""The metrics a paired comparison reports (the paper's four)."""
IMPROVEMENT_METRIC = "average_reward"
"""The per-map score of the probability of improvement: the episode return, which orders episodes by success,
collisions and time at once (success alone is mostly ties)."""


def per_map_scores(outcomes: EpisodeOutcomes, metric: str) -> np.ndarray:
    """One value per test map whose mean over maps is `metric` (NaN for time to goal where the map failed)."""
    if metric == "success_rate":
        return outcomes.success.astype(np.float64)
    if metric == "collision_rate":
        return outcomes.collided.astype(np.float64)
    if metric == "timeout_rate":
        return outcomes.truncated.astype(np.float64)
    if metric == "average_reward":
        return np.asarray(outcomes.returns, dtype=np.float64)
    if metric == "time_to_goal_steps":
        return np.where(outcomes.success, outcomes.steps, np.nan).astype(np.float64)
    raise ValueError(f"metric={metric!r} has no per-map score: allowed success_rate, collision_rate, "
                     "average_reward, timeout_rate, time_to_goal_steps")


def score_table(records: Sequence[EpisodeOutcomes | dict], metric: str) -> np.ndarray:
    """Seeds x maps scores from one record per seed (an `EpisodeOutcomes` or its `to_dict`)."""
    rows = [per_map_scores(record, metric) for record in _parsed(records)]
    if len({len(row) for row in rows}) > 1:
        raise ValueError(f"the seeds played different numbers of maps: {sorted({len(row) for row in rows})}")
    return np.asarray(rows, dtype=np.float64).reshape(len(rows), -1)


@dataclass(frozen=True)
class MeanSquares:
    """The two-way ANOVA of a complete seeds x maps table (one value per cell)."""

    seeds: int
    maps: int
    seed: float
    map: float
    residual: float

    @classmethod
    def of(cls, table: np.ndarray) -> MeanSquares:
        table = np.asarray(table, dtype=np.float64)
        seeds, maps = table.shape
        if seeds < 2 or maps < 2:
            raise ValueError(f"a seeds x maps table needs at least 2 of each, got {seeds} x {maps}")
        grand = table.mean()
        seed_means, map_means = table.mean(axis=1), table.mean(axis=0)
        residual = table - seed_means[:, None] - map_means[None, :] + grand
        return cls(seeds, maps, seed=maps * float(np.sum((seed_means - grand) ** 2)) / (seeds - 1),
                   map=seeds * float(np.sum((map_means - grand) ** 2)) / (maps - 1),
                   residual=float(np.sum(residual ** 2)) / ((seeds - 1) * (maps - 1)))

    def components(self) -> VarianceComponents:
        """Method-of-moments variance components, each clamped at zero."""
        return VarianceComponents(seed=max((self.seed - self.residual) / self.maps, 0.0),
                                  map=max((self.map - self.residual) / self.seeds, 0.0),
                                  residual=max(self.residual, 0.0))


@dataclass(frozen=True)
class VarianceComponents:
    """Variances of the seed effect, the map effect and the noise of a per-map difference (or score)."""

    seed: float
    map: float
    residual: float

    def variance_of_mean(self, seeds: int, maps: int) -> float:
        """The variance of the grand mean of a seeds x maps table drawn from this model."""
        return self.seed / seeds + self.map / maps + self.residual / (seeds * maps)

    def degrees_of_freedom(self, seeds: int, maps: int) -> float:
        """Satterthwaite's degrees of freedom of that variance's estimate from the table's mean squares."""
        ms_seed = self.residual + maps * self.seed
        ms_map = self.residual + seeds * self.map
        return _satterthwaite(ms_seed, ms_map, self.residual, seeds, maps)


def _satterthwaite(ms_seed: float, ms_map: float, ms_residual: float, seeds: int, maps: int) -> float:
    """Degrees of freedom of MS_seed + MS_map - MS_residual; seeds - 1 when the map term adds nothing."""
    if ms_map <= ms_residual:
        return float(seeds - 1)
    total = ms_seed + ms_map - ms_residual
    spread = (ms_seed ** 2 / (seeds - 1) + ms_map ** 2 / (maps - 1)
              + ms_residual ** 2 / ((seeds - 1) * (maps - 1)))
    return float(total ** 2 / spread) if spread > 0 else float(seeds - 1)


def crossed_interval(table: np.ndarray, confidence: float = CONFIDENCE) -> tuple[float, float, float, float]:
    """(mean, ci_low, ci_high, degrees of freedom) of the grand mean of a complete seeds x maps table under the
    two-way random-effects model. When the map term is not above the noise the variance is the seed term alone,
    var(seed means) / S with S - 1 degrees of freedom: exactly the t-interval over the seeds' means."""
    squares = MeanSquares.of(table)
    mean = float(np.mean(table))
    seeds, maps = squares.seeds, squares.maps
    if squares.map <= squares.residual:
        variance = squares.seed / (seeds * maps)
    else:
        variance = (squares.seed + squares.map - squares.residual) / (seeds * maps)
    df = _satterthwaite(squares.seed, squares.map, squares.residual, seeds, maps)
    if variance <= 0.0:
        return mean, mean, mean, df
    half = t_quantile(confidence, df) * math.sqrt(variance)
    return mean, mean - half, mean + half, df


def verdict(low: float, high: float, metric: str) -> str:
    """better, worse or not distinguishable, from the interval of subject minus other on `metric`."""
    if low > 0.0 or high < 0.0:
        return BETTER if (low > 0.0) == HIGHER_IS_BETTER[metric] else WORSE
    return UNCLEAR


@dataclass(frozen=True)
class PairedDifference:
    """Subject minus other on one metric, over the same seeds and maps."""

    metric: str
    difference: float | None
    """None where nothing can be compared (time to goal when no map was solved by both)."""
    ci_low: float | None
    ci_high: float | None
    degrees_of_freedom: float | None
    seeds: int
    maps: int
    """Maps per seed behind the difference (for time to goal: the fewest that both policies solved on a seed)."""
    verdict: str

    def to_dict(self) -> dict:
        return asdict(self)


def paired_difference(subject: np.ndarray, other: np.ndarray, metric: str,
                      confidence: float = CONFIDENCE) -> PairedDifference:
    """The paired difference of two seeds x maps score tables (rows: the same seeds, columns: the same maps)."""
    subject, other = np.asarray(subject, dtype=np.float64), np.asarray(other, dtype=np.float64)
    if subject.shape != other.shape or subject.ndim != 2:
        raise ValueError(f"paired tables must be seeds x maps of one shape, got {subject.shape} and {other.shape}")
    seeds, maps = subject.shape
    if metric == "time_to_goal_steps":  # only where both solved the map: per seed, then over seeds
        both = ~np.isnan(subject) & ~np.isnan(other)
        kept = [s for s in range(seeds) if both[s].any()]
        per_seed = [float(np.mean(subject[s, both[s]] - other[s, both[s]])) for s in kept]
        solved = min((int(both[s].sum()) for s in kept), default=0)
        if not per_seed:
            return PairedDifference(metric, None, None, None, None, 0, 0, UNCLEAR)
        mean, low, high = t_interval(per_seed, confidence)
        if len(per_seed) < 2:
            return PairedDifference(metric, mean, None, None, None, len(per_seed), solved, ONE_SEED)
        return PairedDifference(metric, mean, low, high, len(per_seed) - 1.0, len(per_seed), solved,
                                verdict(low, high, metric))
    difference = subject - other
    if np.isnan(difference).any():
        raise ValueError(f"{metric} scores have missing maps: a paired table must be complete")
    if seeds < 2:
        return PairedDifference(metric, float(difference.mean()), None, None, None, seeds, maps, ONE_SEED)
    mean, low, high, df = crossed_interval(difference, confidence)
    return PairedDifference(metric, mean, low, high, df, seeds, maps, verdict(low, high, metric))


def probability_of_improvement(subject: np.ndarray, other: np.ndarray, higher_is_better: bool = True,
                               confidence: float = CONFIDENCE) -> tuple[float, float, float]:
    """(P, ci_low, ci_high): P(subject > other) as rliable defines it, with maps as its tasks. On each map, the
    share of (subject seed, other seed) pairs where the subject's score is better, ties counting one half; then
    the mean over maps. P is a U-statistic over subject seeds, other seeds and maps; its interval is Student's t
    with the first-order variance of each (DeLong's for an AUC, plus the maps' term) and Satterthwaite's
    degrees of freedom. It covered 95-96% in simulation where rliable's percentile bootstrap covered 90-91% at 5 seeds
    (benchmarks/interval_coverage.py)."""
    subject, other = np.asarray(subject, dtype=np.float64), np.asarray(other, dtype=np.float64)
    if subject.ndim != 2 or other.ndim != 2 or subject.shape[1] != other.shape[1]:
        raise ValueError(f"need two seeds x maps tables over the same maps, got {subject.shape} and {other.shape}")
    if np.isnan(subject).any() or np.isnan(other).any():
        raise ValueError("probability of improvement needs a score on every map")
    return _u_statistic_interval(improvement_wins(subject, other, higher_is_better), confidence)


def improvement_wins(subject: np.ndarray, other: np.ndarray, higher_is_better: bool = True) -> np.ndarray:
    """subject seed x other seed x map: 1 where the subject's score is better, 1/2 on a tie, 0 where worse."""
    gap = (1.0 if higher_is_better else -1.0) * (subject[:, None, :] - other[None, :, :])
    return (gap > 0).astype(np.float64) + 0.5 * (gap == 0)


def _u_statistic_interval(wins: np.ndarray, confidence: float) -> tuple[float, float, float]:
    """The mean of a subject seeds x other seeds x maps array with a t-interval from its three first-order
    variance terms (each sample's spread of its own means, over its size)."""
    estimate = float(wins.mean())
    terms, sizes = [], []
    for axis, size in enumerate(wins.shape):
        if size >= 2:
            means = wins.mean(axis=tuple(a for a in range(3) if a != axis))
            terms.append(float(means.var(ddof=1)) / size)
            sizes.append(size)
    variance = sum(terms)
    if variance <= 0.0:
        return estimate, estimate, estimate
    df = variance ** 2 / sum(t ** 2 / (n - 1) for t, n in zip(terms, sizes) if t > 0)
    half = t_quantile(confidence, df) * math.sqrt(variance)
    return estimate, max(estimate - half, 0.0), min(estimate + half, 1.0)


def detectable_difference(components: VarianceComponents, seeds: int, maps: int,
                          confidence: float = CONFIDENCE, power: float = 0.8) -> float:
    """The smallest true difference that the paired test at `confidence` finds with probability `power` in a
    seeds x maps design: (t at 1 - alpha/2 + t at power, both with the design's degrees of freedom) x the
    standard error the design would have with these variance components."""
    if seeds < 2 or maps < 1:
        raise ValueError(f"a design needs at least 2 seeds and 1 map, got {seeds} x {maps}")
    if not 0.0 < power < 1.0:
        raise ValueError(f"power={power} must lie strictly between 0 and 1")
    df = components.degrees_of_freedom(seeds, max(maps, 2))
    factor = t_quantile(confidence, df) + float(t.ppf(power, df))
    return factor * math.sqrt(components.variance_of_mean(seeds, maps))


DETECTABLE_SEEDS = (5, 10)
"""The seed counts whose smallest detectable success difference a comparison reports."""


@dataclass(frozen=True)
class PairComparison:
    """Subject against other on the same seeds and maps: a paired difference per metric, P(subject better)
    on the episode return, and the smallest success difference designs of 5 and 10 seeds would detect."""

    subject: str
    other: str
    differences: dict[str, PairedDifference]
    improvement: tuple[float, float, float]
    """P(subject better) with its interval, on the per-map return."""
    detectable: dict[int, float]
    """Seeds -> the success difference found with 80% power (on this comparison's maps); empty with one seed."""

    def to_dict(self) -> dict:
        return {"subject": self.subject, "other": self.other,
                "differences": {m: d.to_dict() for m, d in self.differences.items()},
                "improvement": list(self.improvement), "detectable": {str(k): v for k, v in self.detectable.items()}}

    @classmethod
    def from_dict(cls, record: dict) -> PairComparison:
        return cls(record["subject"], record["other"],
                   {m: PairedDifference(**d) for m, d in record["differences"].items()},
                   tuple(record["improvement"]), {int(k): v for k, v in record["detectable"].items()})


def _parsed(records: Sequence[EpisodeOutcomes | dict]) -> list[EpisodeOutcomes]:
    """Records as `EpisodeOutcomes`, each JSON record parsed once."""
    return [r if isinstance(r, EpisodeOutcomes) else EpisodeOutcomes.from_dict(r) for r in records]


def compare_pair(subject: str, other: str, subject_records: Sequence[EpisodeOutcomes | dict],
                 other_records: Sequence[EpisodeOutcomes | dict]) -> PairComparison:
    """Compare two policies from their per-seed records (the same seeds in the same order, the same maps)."""
    if len(subject_records) != len(other_records):
        raise ValueError(f"{subject} has {len(subject_records)} seeds and {other} {len(other_records)}: a paired "
                         "comparison needs the same seeds")
    subject_records, other_records = _parsed(subject_records), _parsed(other_records)
    tables = {m: (score_table(subject_records, m), score_table(other_records, m)) for m in PAIRED_METRICS}
    differences = {m: paired_difference(a, b, m) for m, (a, b) in tables.items()}
    a, b = tables[IMPROVEMENT_METRIC]
    improvement = probability_of_improvement(a, b, HIGHER_IS_BETTER[IMPROVEMENT_METRIC])
    success_a, success_b = tables["success_rate"]
    detectable = {}
    if success_a.shape[0] >= 2 and success_a.shape[1] >= 2:
        components = MeanSquares.of(success_a - success_b).components()
        detectable = {n: detectable_difference(components, n, success_a.shape[1]) for n in DETECTABLE_SEEDS}
    return PairComparison(subject, other, differences, improvement, detectable)


def seed_paired_difference(subject: Sequence[float | None], other: Sequence[float | None], metric: str,
                           confidence: float = CONFIDENCE) -> PairedDifference:
    """The paired difference from per-seed values only (the same seeds in order; seeds missing either dropped),
    with a t-interval over the seeds: what is left when the per-map outcomes were not kept."""
    pairs = [(float(a), float(b)) for a, b in zip(subject, other)
             if a is not None and b is not None and not math.isnan(float(a)) and not math.isnan(float(b))]
    if not pairs:
        return PairedDifference(metric, None, None, None, None, 0, 0, UNCLEAR)
    mean, low, high = t_interval([a - b for a, b in pairs], confidence)
    if len(pairs) < 2:
        return PairedDifference(metric, mean, None, None, None, 1, 0, ONE_SEED)
    return PairedDifference(metric, mean, low, high, len(pairs) - 1.0, len(pairs), 0, verdict(low, high, metric))
