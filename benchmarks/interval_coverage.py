"""Coverage of rilnav's intervals, measured by simulation (docs/statistics.md quotes its output).

1. A mean over few seeds: the Student-t interval (rilnav's), the percentile bootstrap (rilnav's before), and the
   studentized bootstrap, on normal scores and on skewed, beta-distributed success rates, at 5 and 10 seeds.
2. A paired difference on shared maps, from a seeds x maps model with seed effects, map effects and noise:
   rilnav's crossed random-effects interval, a t-interval over the seeds' mean differences (maps treated as
   fixed), and a t-interval over all cells as if independent.
3. The probability of improvement: rilnav's U-statistic t-interval, and rliable's percentile bootstrap (each
   policy's seeds and the maps resampled), against its true value.

    .venv/bin/python benchmarks/interval_coverage.py [--repetitions 2000]
"""

from __future__ import annotations

import argparse
import math

import numpy as np
from scipy import stats as scipy_stats

from rilnav.experiments.paired import crossed_interval, improvement_wins, probability_of_improvement
from rilnav.experiments.stats import bootstrap_ci, t_interval


def studentized_bootstrap(values: np.ndarray, rng: np.random.Generator, resamples: int = 2000
                          ) -> tuple[float, float, float]:
    """The bootstrap-t interval of the mean (resamples with zero spread dropped)."""
    n, mean, sd = len(values), values.mean(), values.std(ddof=1)
    draws = values[rng.integers(0, n, size=(resamples, n))]
    spread = draws.std(axis=1, ddof=1)
    kept = spread > 0
    t = (draws.mean(axis=1)[kept] - mean) / (spread[kept] / math.sqrt(n))
    low_t, high_t = np.quantile(t, [0.025, 0.975])
    return mean, mean - high_t * sd / math.sqrt(n), mean - low_t * sd / math.sqrt(n)


def coverage(intervals: list[tuple[float, float, float]], truth: float) -> tuple[float, float]:
    """(share of intervals containing `truth`, median width)."""
    hits = [low <= truth <= high for _, low, high in intervals]
    return float(np.mean(hits)), float(np.median([high - low for _, low, high in intervals]))


def seed_means(repetitions: int) -> None:
    print("1. a mean over seeds: coverage of nominal 95% intervals (median width)")
    print(f"{'data':<28}{'seeds':>6}{'t (rilnav)':>22}{'percentile bootstrap':>24}{'studentized bootstrap':>24}")
    rng = np.random.default_rng(0)
    cases = {"normal(0.90, 0.02)": (lambda n: rng.normal(0.9, 0.02, size=n), 0.9),
             "beta(45, 3): mean 0.9375": (lambda n: rng.beta(45, 3, size=n), 45 / 48)}
    for name, (draw, truth) in cases.items():
        for seeds in (5, 10):
            samples = [draw(seeds) for _ in range(repetitions)]
            found = [coverage([t_interval(s) for s in samples], truth),
                     coverage([bootstrap_ci(s, resamples=2000, seed=i) for i, s in enumerate(samples)], truth),
                     coverage([studentized_bootstrap(s, rng) for s in samples], truth)]
            cells = "".join(f"{f'{c:.3f} ({w:.4f})':>24}" for c, w in found)
            print(f"{name:<28}{seeds:>6}{cells}")


def paired_differences(repetitions: int) -> None:
    print("\n2. a paired difference on shared maps "
          "(d = 0.03 + seed effect sd 0.02 + map effect sd 0.05 + noise sd 0.1)")
    print(f"{'seeds x maps':<16}{'crossed (rilnav)':>22}{'t over seed means':>22}{'cells as independent':>24}")
    rng = np.random.default_rng(1)
    for seeds, maps in ((5, 40), (10, 40), (5, 200)):
        tables = (0.03 + rng.normal(0, 0.02, size=(repetitions, seeds, 1))
                  + rng.normal(0, 0.05, size=(repetitions, 1, maps))
                  + rng.normal(0, 0.1, size=(repetitions, seeds, maps)))
        found = [coverage([crossed_interval(t)[:3] for t in tables], 0.03),
                 coverage([t_interval(t.mean(axis=1)) for t in tables], 0.03),
                 coverage([t_interval(t.ravel()) for t in tables], 0.03)]
        cells = "".join(f"{f'{c:.3f} ({w:.4f})':>22}" for c, w in found)
        print(f"{f'{seeds} x {maps}':<16}{cells}")


def percentile_improvement(x: np.ndarray, y: np.ndarray, rng: np.random.Generator, resamples: int = 1000
                           ) -> tuple[float, float, float]:
    """rliable's interval of P(x > y): a percentile bootstrap over each policy's seeds and the maps."""
    wins = improvement_wins(x, y)
    n_x, n_y, maps = wins.shape
    counts_x = rng.multinomial(n_x, np.full(n_x, 1.0 / n_x), size=resamples)
    counts_y = rng.multinomial(n_y, np.full(n_y, 1.0 / n_y), size=resamples)
    counts_maps = rng.multinomial(maps, np.full(maps, 1.0 / maps), size=resamples)
    by_pair = (counts_maps @ wins.reshape(n_x * n_y, maps).T).reshape(resamples, n_x, n_y)
    draws = np.einsum("ri,rij,rj->r", counts_x, by_pair, counts_y) / (n_x * n_y * maps)
    low, high = np.quantile(draws, [0.025, 0.975])
    return float(wins.mean()), float(low), float(high)


def improvement(repetitions: int) -> None:
    print("\n3. probability of improvement: x = 0.1 + seed + map + noise, y = seed + map + noise (sds 0.1, 0.3, 0.2)")
    rng = np.random.default_rng(2)
    truth = float(scipy_stats.norm.cdf(0.1 / math.sqrt(2 * 0.1 ** 2 + 2 * 0.2 ** 2)))
    print(f"true P(x > y) = {truth:.4f}")
    print(f"{'seeds x maps':<16}{'U-statistic t (rilnav)':>26}{'percentile bootstrap (rliable)':>32}")
    for seeds, maps in ((5, 100), (10, 100), (5, 500)):
        ours, theirs = [], []
        for _ in range(repetitions // 2):
            shared = rng.normal(0, 0.3, size=(1, maps))
            x = 0.1 + rng.normal(0, 0.1, size=(seeds, 1)) + shared + rng.normal(0, 0.2, size=(seeds, maps))
            y = rng.normal(0, 0.1, size=(seeds, 1)) + shared + rng.normal(0, 0.2, size=(seeds, maps))
            ours.append(probability_of_improvement(x, y))
            theirs.append(percentile_improvement(x, y, rng))
        cells = [coverage(ours, truth), coverage(theirs, truth)]
        print(f"{f'{seeds} x {maps}':<16}" + f"{f'{cells[0][0]:.3f} ({cells[0][1]:.4f})':>26}"
              f"{f'{cells[1][0]:.3f} ({cells[1][1]:.4f})':>32}   ({repetitions // 2} repetitions)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repetitions", type=int, default=2000)
    args = parser.parse_args()
    seed_means(args.repetitions)
    paired_differences(args.repetitions)
    improvement(args.repetitions)


if __name__ == "__main__":
    main()
