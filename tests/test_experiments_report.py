"""Intervals, summaries and comparison reports: correct numbers, honest sentences, atomic files."""

import json
import math
import os

import numpy as np
import pytest

from rilnav.experiments.compare_report import (bar_chart, format_table, markdown_table, paired_lines, paired_table,
                                               write_markdown)
from rilnav.experiments.paired import compare_pair
from rilnav.experiments.stats import bootstrap_ci, summarise
from rilnav.rollout import EpisodeOutcomes


def _summary(mean, low, high, n=5):
    return {"mean": mean, "ci_low": low, "ci_high": high, "per_seed": [mean] * n}


def _results():
    return {
        "random": {"success_rate": _summary(0.1, 0.05, 0.15), "collision_rate": _summary(0.8, 0.7, 0.9)},
        "ril": {"success_rate": _summary(0.981, 0.975, 0.986), "collision_rate": _summary(0.01, 0.005, 0.015),
                "time_to_goal_seconds": _summary(2.1e-4, 2.0e-4, 2.2e-4)},
        "rl": {"success_rate": _summary(0.886, 0.870, 0.899), "collision_rate": _summary(0.012, 0.008, 0.02)},
        "il": {"success_rate": _summary(0.995, 0.990, 0.998), "collision_rate": _summary(0.2, 0.15, 0.25),
               "average_reward": {"mean": None, "ci_low": None, "ci_high": None, "per_seed": [None]}},
        "ppo": {"success_rate": _summary(0.5, 0.5, 0.5, n=1)},
    }


def test_constant_values_give_a_zero_width_interval_at_the_value():
    for value, n in ((0.1, 7), (0.3, 9), (1.0, 50)):
        mean, low, high = bootstrap_ci([value] * n)
        assert low == high == mean == pytest.approx(value)


def test_interval_contains_the_mean_and_narrows_as_n_grows():
    rng = np.random.default_rng(1)
    widths = []
    for n in (10, 100, 400):
        values = rng.normal(5.0, 1.0, size=n)
        mean, low, high = bootstrap_ci(values.tolist(), resamples=2000)
        assert low < mean < high and mean == pytest.approx(values.mean())
        widths.append(high - low)
    assert widths[0] > widths[1] > widths[2]


def test_same_seed_same_interval_and_other_seed_differs():
    values = [0.2, 0.9, 0.4, 0.7, 0.5]
    assert bootstrap_ci(values, seed=3) == bootstrap_ci(values, seed=3)
    assert bootstrap_ci(values, seed=3) != bootstrap_ci(values, seed=4)


def test_none_and_nan_are_dropped_and_empty_is_nan():
    assert bootstrap_ci([1.0, None, 3.0, math.nan], seed=0) == bootstrap_ci([1.0, 3.0], seed=0)
    assert bootstrap_ci([5.0, None]) == (5.0, 5.0, 5.0)
    assert all(math.isnan(v) for v in bootstrap_ci([None, math.nan]))
    assert all(math.isnan(v) for v in bootstrap_ci([]))


def test_summarise_is_json_ready_and_keeps_per_seed_order():
    summary = summarise([0.5, None, math.nan, 0.7])
    json.dumps(summary, allow_nan=False)
    assert summary["per_seed"] == [0.5, None, None, 0.7] and summary["mean"] == pytest.approx(0.6)
    empty = summarise([None, math.nan])
    json.dumps(empty, allow_nan=False)
    assert empty["mean"] is None and empty["ci_low"] is None and empty["per_seed"] == [None, None]


def test_format_table_lists_every_algorithm_in_order_and_handles_missing():
    table = format_table(_results())
    lines = table.splitlines()
    labels = ["RL (DQN)", "IL (BC)", "RIL", "random", "ppo"]
    assert [line.split("  ")[0].strip() for line in lines[2:]] == labels
    assert "0.981 [0.975, 0.986]" in table and "2.1e-04 [2.0e-04, 2.2e-04]" in table and " - " in lines[3]
    assert "0.500" in lines[-1] and "0.500 [" not in lines[-1]  # zero-width interval: just the mean
    header = lines[0]
    assert all(line.find("0.") >= header.find("success_rate") for line in lines[2:])  # aligned columns
    markdown = markdown_table(_results())
    assert markdown.startswith("| algorithm | success_rate") and markdown.count("\n") == 6


def _outcomes(success):
    success = np.asarray(success, dtype=bool)
    return EpisodeOutcomes(returns=np.where(success, 1.0, -1.0), steps=np.where(success, 8, 20),
                           success=success, collided=~success, truncated=np.zeros(len(success), dtype=bool),
                           decision_seconds=np.zeros(len(success)))


def _pairs():
    """RIL solves every map; RL fails maps 0-9 of 40 on every seed; IL fails map 0 on seed 0 only."""
    seeds = range(4)
    ril = [_outcomes(np.ones(40)) for _ in seeds]
    rl = [_outcomes(np.arange(40) >= 10) for _ in seeds]
    il = [_outcomes(~((np.arange(40) == 0) & (seed == 0))) for seed in seeds]
    return [compare_pair("ril", "rl", ril, rl).to_dict(), compare_pair("ril", "il", ril, il).to_dict()]


def test_paired_sentences_give_the_verdict_from_the_paired_interval():
    lines = paired_lines(_pairs())
    assert lines[0].startswith("RIL vs RL (DQN) on success rate: better, +0.250 [")
    assert lines[0].endswith("(4 seeds x 40 maps, paired).")
    assert lines[1].startswith("RIL vs RL (DQN) on collision rate: better, -0.250 [")  # lower is better
    assert lines[2].startswith("RIL vs IL (BC) on success rate: not distinguishable, +0.006 [")
    one_seed = compare_pair("ril", "rl", [_outcomes(np.ones(40))], [_outcomes(np.arange(40) >= 10)]).to_dict()
    assert paired_lines([one_seed])[0] == "RIL vs RL (DQN) on success rate: +0.250 on one seed, so not tested."


def test_paired_table_has_a_row_per_pair_with_improvement_and_detectable_difference():
    table = paired_table(_pairs())
    lines = table.splitlines()
    assert len(lines) == 4 and lines[2].startswith("| RIL vs RL (DQN) | +0.250 [")
    assert "P(better), on return" in lines[0] and "detectable success difference (5 / 10 seeds)" in lines[0]
    assert " 0.625 [" in lines[2]  # ties count one half: 10 of 40 maps won, 30 tied


def test_write_markdown_writes_a_complete_report(tmp_path):
    path = write_markdown(
        tmp_path / "report.md", _results(), title="Comparison", config={"seeds": 5, "maps": [1, 2]},
        notes=["a note"], chart="chart.png", gif="episode.gif", paired=_pairs(),
    )
    text = path.read_text()
    assert text.startswith("# Comparison") and "over 5 seeds" in text and "Student-t intervals" in text
    assert "## Paired comparisons" in text and "- RIL vs RL (DQN)" in text and "- a note" in text
    assert "(chart.png)" in text and "(episode.gif)" in text
    config_block = text.split("```json\n")[1].split("\n```")[0]
    assert json.loads(config_block) == {"seeds": 5, "maps": [1, 2]}
    assert [p.name for p in tmp_path.iterdir()] == ["report.md"]


def test_bar_chart_writes_a_png_without_temporaries(tmp_path):
    path = bar_chart(tmp_path / "chart.png", _results())
    assert path.read_bytes()[:4] == b"\x89PNG"
    assert [p.name for p in tmp_path.iterdir()] == ["chart.png"]


def test_bar_chart_into_a_missing_folder_fails_before_writing(tmp_path):
    (tmp_path / "file").write_bytes(b"x")
    for target in (tmp_path / "missing" / "chart.png", tmp_path / "file" / "chart.png", tmp_path):
        with pytest.raises((OSError, ValueError)):
            bar_chart(target, _results())
    assert [p.name for p in tmp_path.iterdir()] == ["file"]


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0, reason="root may write read-only folders")
def test_bar_chart_into_a_read_only_folder_leaves_no_file(tmp_path):
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    try:
        with pytest.raises((OSError, ValueError)):
            bar_chart(folder / "chart.png", _results())
        assert list(folder.iterdir()) == []
    finally:
        folder.chmod(0o755)


def test_a_failed_render_keeps_the_old_file(tmp_path, monkeypatch):
    import matplotlib.figure

    target = tmp_path / "chart.png"
    target.write_bytes(b"old")

    def fail(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", fail)
    with pytest.raises(OSError):
        bar_chart(target, _results())
    assert target.read_bytes() == b"old" and [p.name for p in tmp_path.iterdir()] == ["chart.png"]
