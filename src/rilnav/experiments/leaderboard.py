"""The leaderboard of a suite database (`rilnav suite`): worlds x learners, success and collision as the mean
over seeds with a 95% t-interval, the best learner per world in bold, the best against the runner-up paired on the
shared test maps (`paired.compare_pair`), the headroom below the expert, where RIL is not the best, learners
that stayed at chance on a seed, and how each integration chooses between its parts by crowding (`switching`). A
heatmap figure per metric, the crowding curves; LEADERBOARD.md is written last, atomically.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import matplotlib
import matplotlib.pyplot as plt
import numpy as np

from rilnav.agents import registry
from rilnav.agents.registry import RIL
from rilnav.atomic import atomic_write, check_writable
from rilnav.experiments import switching
from rilnav.experiments.compare_report import format_cell, label, markdown_rows, save_figure
from rilnav.experiments.paired import BETTER, compare_pair
from rilnav.experiments.stats import Summary, metric_bounds, summarise
from rilnav.experiments.store import ResultsStore
from rilnav.experiments.gate_study import ANALYSIS_MAPS
from rilnav.experiments.suite import PREFIX, REFERENCES, suite_worlds
from rilnav.worlds import catalog

NAME = "LEADERBOARD.md"
METRICS = ("success_rate", "collision_rate")
CHANCE_MARGIN = 0.02
"""A learner's seed is flagged "at chance" when its success is within this of the random policy's mean."""


@dataclass(frozen=True)
class WorldBoard:
    """One world's row of the leaderboard."""

    name: str
    description: str
    learners: dict[str, dict[str, Summary]]
    """learner -> metric -> summary over seeds (registry order)."""
    references: dict[str, dict[str, float]]
    """expert / demonstrator / random -> metric -> mean."""
    outcomes: dict[str, dict[int, dict]]
    """learner -> seed -> per-map record."""
    at_chance: dict[str, list[int]]
    crowding: dict[str, dict] | None = None
    """integration -> its choice by crowding over seeds (`switching.summary`), where the rows hold it (GridNav)."""
    budget: tuple[str, str, str] = ("-", "-", "-")
    """What every DQN was trained for, the demonstrations, and the DQN's replay ratio and discount (`budget_cells`)."""

    @property
    def ranked(self) -> list[str]:
        """Learners by mean success, best first (ties: lower collision, then registry order)."""
        order = list(self.learners)
        return sorted(order, key=lambda n: (-self.learners[n]["success_rate"]["mean"],
                                            self.learners[n]["collision_rate"]["mean"], order.index(n)))

    def best_against_runner_up(self) -> str:
        ranked = self.ranked
        if len(ranked) < 2:
            return "-"
        best, second = ranked[:2]
        seeds = sorted(set(self.outcomes[best]) & set(self.outcomes[second]))
        if not seeds:
            return "-"
        pair = compare_pair(best, second, [self.outcomes[best][s] for s in seeds],
                            [self.outcomes[second][s] for s in seeds])
        difference = pair.differences["success_rate"]
        if difference.ci_low is None:
            return f"{label(best)} − {label(second)}: {difference.difference:+.3f} (one seed)"
        verdict = "better" if difference.verdict == BETTER else "not distinguishable"
        return (f"{label(best)} − {label(second)}: {difference.difference:+.3f} [{difference.ci_low:+.3f}, "
                f"{difference.ci_high:+.3f}], {verdict}")

    @property
    def headroom(self) -> float | None:
        expert = self.references.get("expert", {}).get("success_rate")
        if expert is None or not self.learners:
            return None
        return expert - self.learners[self.ranked[0]]["success_rate"]["mean"]


def load_boards(db_path: str | Path) -> list[WorldBoard]:
    """Every suite world of the database, in the shipped order (then others by name)."""
    store = ResultsStore(db_path, create=False)
    configs = suite_worlds(store)
    if not configs:
        raise ValueError(f"results database {db_path} holds no suite rows: run `rilnav suite --db {db_path}`")
    shipped = catalog.names()
    names = sorted(configs, key=lambda n: (shipped.index(n) if n in shipped else len(shipped), n))
    episodes = store.episodes()
    boards = []
    for name in names:
        rows = store.rows(PREFIX + name)
        by_algo: dict[str, list[dict]] = defaultdict(list)
        for row in rows:
            by_algo[row["algo"]].append(row)
        references = {algo: {m: float(np.mean([r[m] for r in by_algo[algo]])) for m in METRICS}
                      for algo in REFERENCES if by_algo.get(algo)}
        learners, outcomes, at_chance = {}, {}, {}
        chance = references.get("random", {}).get("success_rate", 0.0) + CHANCE_MARGIN
        for algo in registry.learners():
            found = sorted(by_algo.get(algo, []), key=lambda r: r["seed"])
            if not found:
                continue
            learners[algo] = {m: summarise([r[m] for r in found], metric_bounds(m)) for m in METRICS}
            outcomes[algo] = {r["seed"]: episodes[(PREFIX + name, algo, 0, r["seed"])] for r in found
                              if (PREFIX + name, algo, 0, r["seed"]) in episodes}
            low = [r["seed"] for r in found if r["success_rate"] <= chance]
            if low:
                at_chance[algo] = low
        crowding = {algo: switching.summary(tables) for algo in registry.integrations()
                    if (tables := [r["details"]["switching"] for r in by_algo.get(algo, [])
                                   if "switching" in r["details"]])}
        boards.append(WorldBoard(name, configs[name].get("description", ""), learners, references, outcomes,
                                 at_chance, crowding, budget_cells(configs[name])))
    return boards


def budget_cells(config: dict) -> tuple[str, str, str]:
    """A world's recorded suite configuration as its budget's cells: the DQNs' budget (env steps, or episodes and
    the update cap), the demonstrations, and the DQN settings that decide what an env step buys."""
    dqn = config.get(RIL, {}).get("dqn", {})
    parts = [f"{dqn[key]:,} {name}" for key, name in (("env_steps", "env steps"), ("episodes", "episodes"),
                                                       ("iterations", "updates")) if dqn.get(key)]
    steps = " or ".join(parts) + (", whichever first" if len(parts) > 1 else "") if parts else "-"
    demos = f"{config['num_demos']:,}" if config.get("num_demos") else "-"
    settings = (f"ratio {dqn['replay_ratio']:g}, gamma {dqn['gamma']:g}" if {"replay_ratio", "gamma"} <= set(dqn)
                else "-")
    return steps, demos, settings


def _cell(board: WorldBoard, algo: str, metric: str) -> str:
    summary = board.learners.get(algo, {}).get(metric)
    if summary is None:
        return "-"
    text = format_cell(summary, metric)
    return f"**{text}**" if metric == "success_rate" and board.ranked[0] == algo else text


def leaderboard_markdown(boards: list[WorldBoard], algos: list[str], command: str | None = None) -> str:
    lines = ["# rilnav leaderboard", ""]
    if command:
        lines += [f"Made by `{command}`.", ""]
    seeds = sorted({len(s) for b in boards for s in b.outcomes.values()})
    lines += [f"Every learner of the registry on every world, {', '.join(map(str, seeds))} seed(s) per cell, the same "
              "test maps per world for every policy. Cells: mean over seeds [95% t-interval]; the best learner per "
              "world (highest mean success) in bold. References: the world's expert planner, its demonstrator where "
              "that is another policy, a random policy.", ""]
    for metric, title in (("success_rate", "Success"), ("collision_rate", "Collision")):
        lines += [f"## {title}", ""]
        header = ["world", *[label(a) for a in algos], "expert", "demonstrator", "random"]
        body = [[b.name, *[_cell(b, a, metric) for a in algos],
                 *[f"{b.references[r][metric]:.3f}" if r in b.references else "-" for r in REFERENCES]]
                for b in boards]
        lines += [markdown_rows(header, body), "", f"![{title.lower()}](leaderboard_{metric}.png)", ""]
    lines += ["## Best learner per world", "",
              markdown_rows(["world", "best", "paired against the runner-up (success, on the shared maps)",
                             "expert − best", "RIL's rank"],
                            [[b.name, label(b.ranked[0]) if b.learners else "-", b.best_against_runner_up(),
                              "-" if b.headroom is None else f"{b.headroom:+.3f}",
                              f"{b.ranked.index(RIL) + 1} of {len(b.ranked)}" if RIL in b.learners else "-"]
                             for b in boards]), ""]
    not_best = [b.name for b in boards if RIL in b.learners and b.ranked[0] != RIL]
    if not_best:
        lines += [f"RIL is not the best learner on {len(not_best)} of {sum(RIL in b.learners for b in boards)} "
                  f"worlds: {', '.join(not_best)}.", ""]
    headroom = [b.name for b in boards if b.headroom is not None and b.headroom >= 0.05]
    lines += [f"Worlds where the best learner is at least 5 points of success below the expert: "
              f"{', '.join(headroom) if headroom else 'none'}.", ""]
    flagged = [f"{b.name}: {label(a)} on seed(s) {', '.join(map(str, s))}" for b in boards
               for a, s in b.at_chance.items()]
    if flagged:
        lines += [f"At chance (success within {CHANCE_MARGIN} of the random policy's): " + "; ".join(flagged) + ".",
                  ""]
    lines += crowding_section(boards)
    lines += ["## Budgets", "",
              "What every DQN of each world was trained for (RL's and each hybrid's: the same experience for every "
              "online learner), and the demonstrations IL and the hybrids that take them learned from. A shipped "
              "world's budget is its file's `[budget]`, read off learning curves (`benchmarks/world_budgets.py`).", "",
              markdown_rows(["world", "every DQN", "demonstrations", "DQN replay ratio, discount"],
                            [[b.name, *b.budget] for b in boards]), ""]
    lines += ["## Worlds", "", *[f"- **{b.name}**: {b.description}" for b in boards], ""]
    return "\n".join(lines)


def crowding_section(boards: list[WorldBoard]) -> list[str]:
    """The integrations' share of RL's action where their parts disagree, by movers within distance 2, and the
    slope per mover, over seeds (none where no row holds the table)."""
    rows = []
    for board in boards:
        for algo, table in (board.crowding or {}).items():
            levels = [level for level in switching.LEVELS if level in table["rl_share"]]
            shares = " / ".join(f"{table['rl_share'][level]['mean']:.2f}" for level in levels)
            slope = table["slope"]
            interval = "" if slope["ci_low"] is None else f" [{slope['ci_low']:+.3f}, {slope['ci_high']:+.3f}]"
            states = " / ".join(str(table["disagreements"][level]) for level in levels)
            rows.append([board.name, label(algo), f"{shares} ({' / '.join(levels)})",
                         "-" if slope["mean"] is None else f"{slope['mean']:+.3f}{interval}", states])
    if not rows:
        return []
    return ["## How each integration chooses by crowding", "",
            "Where an integration's RL and IL parts disagree, the share of those states in which it took RL's "
            "action, by the number of moving agents within distance 2 of the agent (mean over seeds), on one "
            f"greedy episode of each of the first {ANALYSIS_MAPS} test maps (all, where fewer); the slope of taking "
            "RL's action per extra mover near, mean over seeds [95% t-interval]. The paper's claim is a slope above "
            "0. The oracle between each pair of parts is `rilnav compare --gate-study`'s (docs/results.md); the "
            "suite does not play it.", "",
            markdown_rows(["world", "integration", "RL's share (movers near)", "slope per mover",
                           "disagreement states"], rows), "", "![crowding](leaderboard_crowding.png)", ""]


def crowding_figure(path: Path, boards: list[WorldBoard]) -> Path:
    """One panel per world with crowding tables: each integration's share of RL's action against movers near."""
    matplotlib.use("Agg")
    shown = [board for board in boards if board.crowding]
    figure, axes = plt.subplots(1, len(shown), figsize=(3.2 * len(shown) + 1, 3.2), squeeze=False)
    for axis, board in zip(axes[0], shown, strict=True):
        for algo, table in board.crowding.items():
            levels = [level for level in switching.LEVELS if level in table["rl_share"]]
            means = [table["rl_share"][level]["mean"] for level in levels]
            axis.plot([switching.LEVELS.index(level) for level in levels], means, marker="o", label=label(algo))
        axis.set_xticks(range(len(switching.LEVELS)), switching.LEVELS)
        axis.set(title=board.name, xlabel="movers within distance 2", ylim=(0, 1))
    axes[0][0].set_ylabel("RL's share where parts disagree")
    axes[0][-1].legend(fontsize=7)
    return save_figure(figure, path)


def heatmap(path: Path, boards: list[WorldBoard], algos: list[str], metric: str) -> Path:
    matplotlib.use("Agg")
    values = np.array([[b.learners[a][metric]["mean"] if a in b.learners else np.nan for a in algos]
                       for b in boards], dtype=float)
    figure, axes = plt.subplots(figsize=(1.1 * len(algos) + 2.5, 0.45 * len(boards) + 1.6))
    image = axes.imshow(values, cmap="viridis" if metric == "success_rate" else "magma_r", vmin=0, vmax=1,
                        aspect="auto")
    axes.set_xticks(range(len(algos)), [label(a) for a in algos], rotation=30, ha="right")
    axes.set_yticks(range(len(boards)), [b.name for b in boards])
    for i, board in enumerate(boards):
        for j, algo in enumerate(algos):
            if not np.isnan(values[i, j]):
                bold = metric == "success_rate" and board.ranked[0] == algo
                axes.text(j, i, f"{values[i, j]:.2f}", ha="center", va="center", fontsize=8,
                          color="white" if values[i, j] < 0.6 else "black", fontweight="bold" if bold else "normal")
    axes.set_title(f"{metric.replace('_', ' ')} (mean over seeds)")
    figure.colorbar(image, ax=axes, fraction=0.03)
    return save_figure(figure, path)


def build_leaderboard(db_path: str | Path, out_dir: str | Path, command: str | None = None) -> list[Path]:
    """The heatmaps, then LEADERBOARD.md, in `out_dir`; returns the paths written."""
    boards = load_boards(db_path)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    target = check_writable(out / NAME)
    algos = [a for a in registry.learners() if any(a in b.learners for b in boards)]
    written = [heatmap(out / f"leaderboard_{metric}.png", boards, algos, metric) for metric in METRICS]
    if any(board.crowding for board in boards):
        written.append(crowding_figure(out / "leaderboard_crowding.png", boards))
    with atomic_write(target) as file:
        file.write(leaderboard_markdown(boards, algos, command).encode("utf-8"))
    return [*written, target]
