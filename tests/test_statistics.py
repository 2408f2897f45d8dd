"""The statistics of docs/statistics.md: intervals that cover, paired differences on shared maps, probability of
improvement, detectable differences, and the per-map records they are computed from."""

import json
import math
import sqlite3

import numpy as np
import pytest
from scipy import stats as scipy_stats

from rilnav.experiments.paired import (BETTER, ONE_SEED, UNCLEAR, WORSE, MeanSquares, VarianceComponents,
                                       crossed_interval, detectable_difference, paired_difference,
                                       probability_of_improvement, seed_paired_difference)
from rilnav.experiments.stats import bootstrap_ci, t_interval
from rilnav.experiments.store import ResultsStore
from rilnav.rollout import EpisodeOutcomes

REPETITIONS = 2000


def _covers(interval, truth):
    _, low, high = interval[:3]
    return low <= truth <= high


def test_t_interval_covers_95_percent_of_5_seed_samples_and_the_percentile_bootstrap_does_not():
    rng = np.random.default_rng(0)
    samples = rng.normal(0.9, 0.02, size=(REPETITIONS, 5))
    t_coverage = np.mean([_covers(t_interval(sample), 0.9) for sample in samples])
    percentile_coverage = np.mean([_covers(bootstrap_ci(sample, resamples=1000, seed=i), 0.9)
                                   for i, sample in enumerate(samples)])
    assert 0.93 <= t_coverage <= 0.97
    assert percentile_coverage < 0.88  # measured 0.83: intervals about 60% as wide as they should be


def test_t_interval_is_mean_plus_minus_t_times_standard_error():
    values = [0.91, 0.95, 0.93, 0.97, 0.92]
    mean, low, high = t_interval(values)
    half = scipy_stats.t.ppf(0.975, 4) * np.std(values, ddof=1) / math.sqrt(5)
    assert mean == pytest.approx(0.936) and low == pytest.approx(mean - half) and high == pytest.approx(mean + half)
    assert t_interval([0.5]) == (0.5, 0.5, 0.5)
    assert t_interval([0.4, 0.4, 0.4]) == pytest.approx((0.4, 0.4, 0.4))
    assert all(math.isnan(v) for v in t_interval([None, math.nan]))


def test_a_rates_interval_is_clipped_to_0_1_and_other_metrics_are_not():
    from rilnav.experiments.stats import metric_bounds, summarise

    values = [1.0, 1.0, 0.6]
    assert summarise(values, metric_bounds("success_rate"))["ci_high"] == 1.0
    assert summarise(values, metric_bounds("average_reward"))["ci_high"] > 1.0
    assert summarise(values, metric_bounds("success_rate"))["ci_low"] == pytest.approx(t_interval(values)[1])


def _crossed_samples(rng, seeds=5, maps=40, mu=0.03, seed_sd=0.02, map_sd=0.05, noise_sd=0.1):
    seed_effect = rng.normal(0, seed_sd, size=(REPETITIONS, seeds, 1))
    map_effect = rng.normal(0, map_sd, size=(REPETITIONS, 1, maps))
    noise = rng.normal(0, noise_sd, size=(REPETITIONS, seeds, maps))
    return mu + seed_effect + map_effect + noise


def test_crossed_interval_covers_the_true_difference_over_seeds_and_maps():
    rng = np.random.default_rng(1)
    tables = _crossed_samples(rng)
    coverage = np.mean([_covers(crossed_interval(table), 0.03) for table in tables])
    assert 0.93 <= coverage <= 0.97
    # Treating the 200 cells as independent ignores that seeds and maps repeat: it covers far less.
    naive = np.mean([_covers(t_interval(table.ravel()), 0.03) for table in tables])
    assert naive < 0.85


def test_crossed_interval_is_the_seed_t_interval_when_maps_add_nothing():
    rng = np.random.default_rng(2)
    table = rng.normal(0, 0.01, size=(5, 30)) + rng.normal(0, 0.2, size=(5, 1))  # seed effects only
    assert MeanSquares.of(table).map <= MeanSquares.of(table).residual * 2
    mean, low, high, df = crossed_interval(table)
    expected = t_interval(table.mean(axis=1))
    if MeanSquares.of(table).map <= MeanSquares.of(table).residual:
        assert (mean, low, high) == pytest.approx(expected) and df == 4
    else:  # a small map term: the interval is at least as wide as the seeds' own
        assert high - low >= expected[2] - expected[1] - 1e-12


def test_paired_difference_on_policies_that_differ_on_exactly_known_maps():
    seeds, maps = 4, 50
    subject = np.ones((seeds, maps))
    other = np.ones((seeds, maps))
    other[:, :10] = 0.0  # the other policy fails maps 0 to 9 on every seed
    found = paired_difference(subject, other, "success_rate")
    assert found.difference == pytest.approx(10 / maps) and found.verdict == BETTER
    # No seed effect and no noise: the spread is the maps' alone, a t-interval over the 50 per-map differences.
    per_map = (subject - other).mean(axis=0)
    half = scipy_stats.t.ppf(0.975, maps - 1) * per_map.std(ddof=1) / math.sqrt(maps)
    assert (found.ci_low, found.ci_high) == pytest.approx((10 / maps - half, 10 / maps + half))
    assert found.degrees_of_freedom == pytest.approx(maps - 1)
    assert paired_difference(other, subject, "success_rate").verdict == WORSE
    assert paired_difference(other, subject, "collision_rate").verdict == BETTER  # lower is better
    # The same success rate on other maps: no difference.
    shifted = np.ones((seeds, maps))
    shifted[:, 10:20] = 0.0
    assert paired_difference(shifted, other, "success_rate").difference == 0.0
    assert paired_difference(shifted, other, "success_rate").verdict == UNCLEAR
    # Three maps of fifty, however consistent over seeds, do not say how the policies differ on other maps.
    few = np.ones((seeds, maps))
    few[:, [3, 7, 11]] = 0.0
    assert paired_difference(subject, few, "success_rate").verdict == UNCLEAR


def test_pairing_by_map_is_more_powerful_than_comparing_marginal_intervals():
    rng = np.random.default_rng(3)
    hard = rng.random(200) < 0.3  # maps that are hard for both policies
    seed_skill = rng.normal(0, 0.04, size=(5, 1))
    other = (rng.random((5, 200)) > np.where(hard, 0.6, 0.05) + seed_skill).astype(float)
    subject = np.maximum(other, (rng.random((5, 200)) < 0.03).astype(float))  # wins a few maps, loses none
    found = paired_difference(subject, other, "success_rate")
    assert found.verdict == BETTER
    marginal_subject, marginal_other = t_interval(subject.mean(axis=1)), t_interval(other.mean(axis=1))
    assert marginal_subject[1] < marginal_other[2]  # the marginal intervals overlap: no verdict from them


def test_time_to_goal_is_compared_on_the_maps_both_solved():
    subject = np.array([[8.0, np.nan, 10.0], [9.0, 7.0, np.nan]])
    other = np.array([[9.0, 12.0, np.nan], [10.0, 9.0, 11.0]])
    found = paired_difference(subject, other, "time_to_goal_steps")
    assert found.difference == pytest.approx(np.mean([-1.0, np.mean([-1.0, -2.0])]))
    assert found.maps == 1 and found.seeds == 2
    never = paired_difference(np.full((2, 3), np.nan), other, "time_to_goal_steps")  # no map solved by both
    assert never.difference is None and never.verdict == UNCLEAR and json.dumps(never.to_dict(), allow_nan=False)


def test_one_seed_is_not_tested_and_mismatched_tables_are_refused():
    found = paired_difference(np.ones((1, 10)), np.zeros((1, 10)), "success_rate")
    assert found.verdict == ONE_SEED and found.ci_low is None and found.difference == 1.0
    with pytest.raises(ValueError, match="one shape"):
        paired_difference(np.ones((2, 10)), np.ones((2, 9)), "success_rate")
    assert seed_paired_difference([0.9, 0.8, None], [0.8, 0.7, 0.5], "success_rate").seeds == 2


def test_probability_of_improvement_on_hand_made_cases():
    p, low, high = probability_of_improvement(np.array([[1.0], [3.0]]), np.array([[1.0], [2.0]]))
    assert p == pytest.approx(2.5 / 4)  # pairs: tie (1/2), loss, win, win
    assert probability_of_improvement(np.array([[1.0], [3.0]]), np.array([[1.0], [2.0]]),
                                      higher_is_better=False)[0] == pytest.approx(1.5 / 4)
    assert probability_of_improvement(np.full((3, 20), 2.0), np.full((4, 20), 1.0)) == (1.0, 1.0, 1.0)
    same = np.random.default_rng(4).normal(size=(5, 50))
    p, low, high = probability_of_improvement(same, same)
    assert p == pytest.approx(0.5, abs=0.05) and low < 0.5 < high


def test_probability_of_improvement_interval_covers():
    rng = np.random.default_rng(6)
    truth = scipy_stats.norm.cdf(0.1 / math.sqrt(2 * 0.1 ** 2 + 2 * 0.2 ** 2))  # P(x > y) on every map
    hits = []
    for _ in range(400):
        shared = rng.normal(0, 0.3, size=(1, 50))
        x = 0.1 + rng.normal(0, 0.1, size=(5, 1)) + shared + rng.normal(0, 0.2, size=(5, 50))
        y = rng.normal(0, 0.1, size=(5, 1)) + shared + rng.normal(0, 0.2, size=(5, 50))
        hits.append(_covers(probability_of_improvement(x, y), truth))
    assert 0.93 <= np.mean(hits) <= 0.97


def test_detectable_difference_is_found_with_80_percent_power():
    rng = np.random.default_rng(5)
    components = VarianceComponents(seed=0.02 ** 2, map=0.05 ** 2, residual=0.1 ** 2)
    effect = detectable_difference(components, seeds=5, maps=40)
    tables = _crossed_samples(rng, mu=effect)
    power = np.mean([crossed_interval(table)[1] > 0 for table in tables])
    assert 0.75 <= power <= 0.85
    assert detectable_difference(components, 10, 40) < effect  # more seeds detect smaller differences


def _record(success):
    success = np.asarray(success, dtype=bool)
    return EpisodeOutcomes(np.where(success, 0.91, -1.0), np.where(success, 8, 3), success, ~success,
                           np.zeros(len(success), dtype=bool), np.full(len(success), 1e-4))


def test_episode_outcomes_round_trip_through_json():
    outcomes = _record([True, False, True])
    record = json.loads(json.dumps(outcomes.to_dict()))
    back = EpisodeOutcomes.from_dict(record)
    assert record["success"] == "101" and back.summary().success_rate == outcomes.summary().success_rate
    assert np.array_equal(back.steps, outcomes.steps) and np.array_equal(back.returns, outcomes.returns)
    with pytest.raises(ValueError, match="malformed"):
        EpisodeOutcomes.from_dict({**record, "steps": [1]})
    with pytest.raises(ValueError, match="malformed"):
        EpisodeOutcomes.from_dict({"success": "1"})
    with pytest.raises(ValueError, match="malformed"):
        EpisodeOutcomes.from_dict({**record, "returns": 0.5})


def _row(algo, seed, outcomes):
    metrics = outcomes.summary().to_dict()
    return {"sweep": "episodes", "algo": algo, "x": 100, "seed": seed, **metrics, "config_hash": "h",
            "version": "0", "duration_seconds": 1.0, "started_at": "t", "finished_at": "t", "details": {},
            "outcomes": outcomes.to_dict()}


def test_the_store_keeps_every_cells_per_map_record_and_upgrades_a_version_1_database(tmp_path):
    path = tmp_path / "results.db"
    store = ResultsStore(path)
    store.add([_row("ril", 0, _record([True, True])), _row("rl", 0, _record([True, False]))])
    assert store.episodes()[("episodes", "rl", 100, 0)]["success"] == "10"
    with sqlite3.connect(path) as connection:  # what a database of the previous schema looks like
        connection.execute("DROP TABLE episodes")
        connection.execute("UPDATE meta SET value = '1' WHERE key = 'schema_version'")
    assert ResultsStore(path, create=False).episodes() == {}
    assert len(ResultsStore(path, create=False).rows()) == 2
    upgraded = ResultsStore(path)
    upgraded.add([_row("il", 0, _record([False, True]))])
    assert list(upgraded.episodes()) == [("episodes", "il", 100, 0)]
