"""The sweeps report: every figure, the right numbers in the tables, honest verdicts, IQM, atomic output."""

import numpy as np
import pytest

from rilnav.experiments import report
from rilnav.experiments.compare_report import CHART_METRICS, format_cell
from rilnav.experiments.report import bootstrap_iqm, build_report, compact_points, interquartile_mean
from rilnav.experiments.stats import metric_bounds, summarise
from rilnav.experiments.store import METRICS, GateWeight, ResultsStore

NOW = "2024-01-01T00:00:00+00:00"
CONFIGS = {
    "episodes": {"axis": "training episodes", "method": "A learning curve read off one run per seed.",
                 "seeds": 3, "test_maps": 20},
    "iterations": {"axis": "gradient updates", "method": "One run per seed, read every 1000 updates.",
                   "seeds": 3, "test_maps": 20},
    "demos": {"axis": "expert demonstrations", "method": "One fresh run per cell.", "seeds": 3, "test_maps": 20},
}
SEEDS = (0, 1, 2)


def _row(sweep, algo, x, seed, details=None, **metrics):
    values = {name: 0.0 for name in METRICS} | {"episodes": 20.0} | metrics
    return {"sweep": sweep, "algo": algo, "x": x, "seed": seed, **values, "config_hash": f"hash-{sweep}",
            "version": "0.0.0", "duration_seconds": 1.0, "started_at": NOW, "finished_at": NOW,
            "details": details or {}}


def _random_metrics(rng):
    success = float(rng.uniform(0.2, 1.0))
    return {"success_rate": success, "collision_rate": float(rng.uniform(0.0, 0.5)),
            "average_reward": float(rng.normal(0.0, 1.0)),
            "time_to_goal_steps": None if rng.random() < 0.2 else float(rng.uniform(5, 30)),
            "time_to_goal_seconds": float(rng.uniform(1e-4, 5e-4)), "timeout_rate": 1.0 - success}


def _store(path, sweeps):
    store = ResultsStore(path)
    for sweep in sweeps:
        store.register_sweep(sweep, CONFIGS.get(sweep, {}), f"hash-{sweep}", NOW)
    return store


@pytest.fixture(scope="module")
def full(tmp_path_factory):
    """Three sweeps (demos with an unknown algorithm), references and gate weights, reported once."""
    root = tmp_path_factory.mktemp("full")
    rng = np.random.default_rng(7)
    plan = {"episodes": (("rl", "il", "ril"), (100, 200, 300)), "iterations": (("rl", "ril"), (1000, 2000)),
            "demos": (("il", "ril", "ppo"), (500, 1000))}
    rows = [_row(sweep, algo, x, seed, {"gate_kept": (sweep, x, seed) != ("episodes", 100, 1)} if algo == "ril"
                 else None, **_random_metrics(rng))
            for sweep, (algos, xs) in plan.items() for algo in algos for x in xs for seed in SEEDS]
    rows += [_row("reference", "expert", 0, 0, **_random_metrics(rng))]
    rows += [_row("reference", "random", 0, seed, **_random_metrics(rng)) for seed in SEEDS]
    gates = [GateWeight(sweep, x, seed, near, 10 + near, float(rng.uniform(0.2, 0.9)))
             for sweep in ("episodes", "demos") for x in plan[sweep][1] for seed in SEEDS for near in range(3)]
    _store(root / "results.db", plan).add(rows, gates)
    out = root / "report"
    paths = build_report(root / "results.db", out)
    return {"rows": rows, "gates": gates, "out": out, "paths": paths, "text": (out / "REPORT.md").read_text()}


def _values(rows, sweep, algo, x, metric):
    return [r[metric] for r in rows if (r["sweep"], r["algo"], r["x"]) == (sweep, algo, x)]


def test_writes_twelve_figures_the_gate_figure_and_report_last(full):
    figures = {f"{sweep}_{metric}.png" for sweep in ("episodes", "iterations", "demos") for metric in CHART_METRICS}
    assert len(figures) == 12
    assert [p.name for p in full["paths"]][-1] == "REPORT.md"
    assert {p.name for p in full["paths"]} == figures | {"gate_weight.png", "REPORT.md"}
    assert sorted(p.name for p in full["out"].iterdir()) == sorted(p.name for p in full["paths"])  # no temporaries
    for name in figures | {"gate_weight.png"}:
        assert (full["out"] / name).read_bytes().startswith(b"\x89PNG")
        assert f"]({name})" in full["text"]


def test_tables_hold_each_points_mean_and_interval_over_seeds(full):
    rows, text = full["rows"], full["text"]
    for metric in ("success_rate", "time_to_goal_steps", "time_to_goal_seconds"):
        cells = [format_cell(summarise(_values(rows, "episodes", algo, 200, metric), metric_bounds(metric)), metric)
                 for algo in ("rl", "il", "ril")]
        assert "| 200 | " + " | ".join(cells) + " |" in text
    values = _values(rows, "episodes", "ril", 300, "success_rate")
    assert format_cell(summarise(values), "success_rate").startswith(f"{np.mean(values):.3f} [")
    present = [v for r in rows if r["algo"] == "ril" for v in [r["time_to_goal_steps"]] if v is not None]
    assert len(present) < len([r for r in rows if r["algo"] == "ril"])  # some were None, and are dropped
    assert "| x | IL (BC) | RIL | ppo |" in text  # an unknown algorithm gets a column too
    random = [r["success_rate"] for r in rows if r["algo"] == "random"]
    assert f"| success rate | {rows[-4]['success_rate']:.3f} | {np.mean(random):.3f} |" in text
    for config in CONFIGS.values():
        assert config["method"] in text and f'"axis": "{config["axis"]}"' in text


def test_gate_section_uses_each_sweeps_largest_x_and_counts_kept_gates(full):
    text = full["text"]
    weights = [g.mean_weight for g in sorted(full["gates"], key=lambda g: g.seed)
               if (g.sweep, g.x, g.near_agents) == ("episodes", 300, 1)]
    assert f"| `episodes` | 300 | 1 | 3 | 33 | {format_cell(summarise(weights, (0.0, 1.0)), 'x')} |" in text
    assert "| `episodes` | 200 |" not in text and "| `demos` | 1000 | 2 |" in text
    assert "`episodes`: 8 of 9 RIL cells kept a fitted gate; 1 left it untrained" in text


@pytest.fixture()
def constructed(tmp_path):
    """RIL clearly better than RL on success at x = 1000 (worse on collisions), identical at x = 2000."""
    rng = np.random.default_rng(3)
    rows = []
    for seed in range(5):
        noise = float(rng.uniform(-0.01, 0.01))
        rows += [_row("iterations", "ril", 1000, seed, success_rate=0.9 + noise, collision_rate=0.5 + noise),
                 _row("iterations", "rl", 1000, seed, success_rate=0.1 + noise, collision_rate=0.1 + noise)]
        same = {"success_rate": 0.5 + noise, "collision_rate": 0.2 + noise, "average_reward": noise}
        rows += [_row("iterations", algo, 2000, seed, **same) for algo in ("ril", "rl")]
    rows += [_row("reference", "expert", 0, 0, success_rate=1.0), _row("reference", "random", 0, 0)]
    path = tmp_path / "results.db"
    _store(path, ("iterations", "episodes")).add(rows)  # episodes registered, never run
    return path, rows


def test_significance_claims_and_skipped_sweeps_on_a_constructed_case(constructed, tmp_path):
    path, rows = constructed
    paths = build_report(path, tmp_path / "out")
    assert {p.name for p in paths} == {f"iterations_{m}.png" for m in CHART_METRICS} | {"REPORT.md"}
    text = (tmp_path / "out" / "REPORT.md").read_text()
    assert "RIL vs RL (DQN) on success rate: better at x = 1000; worse at —; not distinguishable at 2000" in text
    assert "RIL vs RL (DQN) on collision rate: better at x = —; worse at 1000; not distinguishable at 2000" in text
    assert "RIL vs RL (DQN) on average reward: better at x = —; worse at —; not distinguishable at 1000, 2000" in text
    assert ("success rate: RIL's mean is the best (ties count) at 2 of 2 points; significantly better than every "
            "other algorithm at 1 of 2.") in text
    assert "collision rate: RIL's mean is the best (ties count) at 1 of 2 points" in text
    assert "The claim holds significantly at every point for 0 of 4 metrics." in text
    assert "## Sweep `episodes`" not in text and "without results (skipped): episodes." in text
    assert "No gate weights recorded" in text and not (tmp_path / "out" / "gate_weight.png").exists()
    scores = sorted(r["success_rate"] for r in rows if r["algo"] == "ril")  # 10 (x, seed) scores: drop 2 each end
    assert f"| RIL | {np.mean(scores[2:8]):.3f} [" in text.split("## Interquartile mean")[1]


def test_interquartile_mean_trims_floor_n_over_4_from_each_end():
    assert interquartile_mean([100, 1, 2, 3, 4, 5, 6, -50]) == pytest.approx(3.5)  # keeps 2, 3, 4, 5
    assert interquartile_mean(range(1, 11)) == pytest.approx(5.5)  # n = 10: drops 2 each end, keeps 3..8
    assert interquartile_mean([5, 1, 4, 2, 3]) == pytest.approx(3.0)  # n = 5: drops 1 each end
    assert interquartile_mean([None, 4, 1, 3, 2]) == pytest.approx(2.5)  # None dropped, n = 4
    assert interquartile_mean([7.0]) == 7.0 and np.isnan(interquartile_mean([None]))


def test_bootstrap_iqm_resamples_whole_seeds():
    # seed 0 scores 0 at every x, seed 1 scores 1: a resample is {0, 0}, {0, 1} or {1, 1}, IQM 0, 0.5 or 1;
    # resampling cells one by one would almost never give all zeros, so its interval would not reach 0 and 1.
    assert bootstrap_iqm(np.array([[0.0] * 4, [1.0] * 4])) == (0.5, 0.0, 1.0)
    assert bootstrap_iqm(np.full((5, 3), 0.25)) == (0.25, 0.25, 0.25)
    estimate, low, high = bootstrap_iqm(np.array([[0.1, np.nan], [0.4, 0.5], [0.9, 0.8]]))
    assert low <= estimate <= high and estimate == pytest.approx(interquartile_mean([0.1, 0.4, 0.5, 0.9, 0.8]))


def test_compact_points():
    xs = [100, 200, 300, 400, 500, 600]
    assert compact_points([100, 200, 400, 500, 600], xs) == "100, 200, 400..600"
    assert compact_points([100, 300], xs) == "100, 300" and compact_points([], xs) == "—"


def test_a_database_without_sweep_rows_raises(tmp_path):
    empty = tmp_path / "empty.db"
    ResultsStore(empty)
    with pytest.raises(ValueError, match="holds no sweep results"):
        build_report(empty, tmp_path / "out")
    reference_only = tmp_path / "reference.db"
    ResultsStore(reference_only).add([_row("reference", "expert", 0, 0)])
    with pytest.raises(ValueError, match="holds no sweep results"):
        build_report(reference_only, tmp_path / "out")
    missing = tmp_path / "missing.db"
    with pytest.raises(ValueError, match=str(missing)):
        build_report(missing, tmp_path / "out")
    assert not (tmp_path / "out" / "REPORT.md").exists()


def test_an_output_path_that_is_a_file_raises(constructed, tmp_path):
    (tmp_path / "taken").write_text("")
    with pytest.raises(ValueError, match="cannot create report folder"):
        build_report(constructed[0], tmp_path / "taken")


def test_a_failing_build_leaves_no_report(constructed, tmp_path, monkeypatch):
    calls = []
    real = report.line_figure

    def failing(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise RuntimeError("disk full")
        return real(*args, **kwargs)

    monkeypatch.setattr(report, "line_figure", failing)
    with pytest.raises(RuntimeError, match="disk full"):
        build_report(constructed[0], tmp_path / "out")
    assert [p.name for p in (tmp_path / "out").iterdir()] == ["iterations_success_rate.png"]


def test_report_pairs_cells_on_their_per_map_outcomes(tmp_path):
    from rilnav.rollout import EpisodeOutcomes

    def outcomes(success):
        success = np.asarray(success, dtype=bool)
        return EpisodeOutcomes(np.where(success, 0.9, -1.0), np.where(success, 8, 3), success, ~success,
                               np.zeros(len(success), dtype=bool), np.zeros(len(success)))

    rows = []
    for seed in SEEDS:  # RIL solves all 40 maps; RL fails maps 0-11 on every seed; their seed means are equal
        for algo, success in (("ril", np.ones(40)), ("rl", np.arange(40) >= 12)):
            record = outcomes(success)
            rows.append({**_row("episodes", algo, 100, seed, **record.summary().to_dict()),
                         "outcomes": record.to_dict()})
    path = tmp_path / "results.db"
    _store(path, ("episodes",)).add(rows)
    build_report(path, tmp_path / "out")
    text = (tmp_path / "out" / "REPORT.md").read_text()
    paired = text.split("### Paired differences")[1].split("###")[0]
    assert "| 100 | +0.300 [" in paired and "] better | 0.650 [" in paired  # 12 of 40 won, 28 tied
    assert "RIL vs RL (DQN) on success rate: better at x = 100;" in text
