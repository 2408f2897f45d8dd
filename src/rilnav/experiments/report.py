"""The report of the paper's sweeps, built from a results database: per sweep and metric a figure of each
algorithm's curve over x with its 95% t-interval band and the expert and random reference lines, markdown
tables of every point, RIL's paired differences from every other algorithm at each point (`paired`), interquartile
means over the whole sweep, RIL's gate weights, and how far the paper's claim (RIL best on every metric at every
point) holds.

Every number of a point is the mean over seeds with a Student-t interval (`stats`). RIL and another algorithm
differ at a point when the interval of their paired difference on the same seeds and test maps excludes zero
(from the per-map outcomes the database keeps; a database without them falls back to the per-seed values, paired
by seed). Figures are written first and REPORT.md last, each
atomically, so a failed build never leaves a report that looks complete. matplotlib is imported only inside
the plotting functions; nothing here needs torch.
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import matplotlib
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.ticker import MaxNLocator

from rilnav.agents.registry import RIL
from rilnav.atomic import atomic_write, check_writable
from rilnav.experiments.compare_report import (CHART_METRICS, HIGHER_IS_BETTER, METRICS, difference_cell, format_cell,
                                               improvement_cell, label, markdown_rows, ordered, save_figure, seed_count)
from rilnav.experiments.paired import (BETTER, ONE_SEED, UNCLEAR, WORSE, PairComparison, compare_pair,
                                       seed_paired_difference)
from rilnav.experiments.stats import (  # noqa: F401  (interquartile_mean: part of this module's API)
    CONFIDENCE,
    RESAMPLES,
    Summary,
    bootstrap_iqm,
    interquartile_mean,
    metric_bounds,
    summarise,
)
from rilnav.experiments.store import REFERENCE, GateWeight, ResultsStore
from rilnav.experiments.sweep import SWEEPS  # report order; other sweeps found in a database follow, by name

SUBJECT = RIL
"""The algorithm whose claims are tested against every other one of its sweep."""
REFERENCES = ("expert", "random")
"""The algorithms of the reference pseudo-sweep, drawn as horizontal lines."""
REPORT_NAME = "REPORT.md"
GATE_FIGURE = "gate_weight.png"
NONE = "—"

Row = dict[str, Any]
Curve = dict[int, Summary]
"""x -> summary over the seeds at that x."""


@dataclass(frozen=True)
class SweepData:
    """One sweep's configuration and rows, with each algorithm's curve per metric."""

    name: str
    config: dict[str, Any]
    rows: list[Row]
    algos: list[str]
    xs: list[int]
    curves: dict[str, dict[str, Curve]]
    """algo -> metric -> curve."""
    outcomes: dict[tuple[str, int, int], dict] = field(default_factory=dict)
    """(algo, x, seed) -> the cell's per-map record, where the database kept it."""
    _pairs: dict = field(default_factory=dict, repr=False, compare=False)

    def pair(self, other: str, x: int) -> PairComparison | None:
        """RIL against `other` at x, on the seeds both have; computed once. None when either has no cell there."""
        key = (other, x)
        if key not in self._pairs:
            self._pairs[key] = _pair_at(self, other, x)
        return self._pairs[key]


@dataclass(frozen=True)
class GateRow:
    """RIL's mean gate weight over seeds at one near-agent count, at the largest x of a sweep."""

    sweep: str
    x: int
    near_agents: int
    steps: int
    summary: Summary


@dataclass(frozen=True)
class ReportData:
    """Everything the report shows, read once from the database."""

    db_path: Path
    sweeps: list[SweepData]
    references: dict[str, dict[str, float | None]]
    """Reference algo -> metric -> mean over its rows."""
    gate: list[GateRow]
    registered_only: list[str]
    """Sweeps whose configuration is stored but which have no result rows."""


# ---------------------------------------------------------------------------------------------------- entry


def build_report(db_path: str | Path, out_dir: str | Path) -> list[Path]:
    """Write the figures, then REPORT.md, into `out_dir` (created if missing); returns the paths written."""
    data = load_report_data(db_path)
    out = _prepare_folder(out_dir)
    report_path = check_writable(out / REPORT_NAME)
    text = report_markdown(data)
    colours = _colours(data.sweeps)
    written = [line_figure(out / figure_name(sweep.name, metric), sweep, metric, data.references, colours)
               for sweep in data.sweeps for metric in CHART_METRICS]
    if data.gate:
        written.append(gate_figure(out / GATE_FIGURE, data.gate))
    with atomic_write(report_path) as file:
        file.write(text.encode("utf-8"))
    return [*written, report_path]


def figure_name(sweep: str, metric: str) -> str:
    """The file name of one sweep's figure of one metric."""
    return f"{sweep}_{metric}.png"


def _prepare_folder(out_dir: str | Path) -> Path:
    """`out_dir` as an existing folder, or a one-line `ValueError` saying why it cannot be one."""
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ValueError(f"cannot create report folder {out}: {error.strerror or error}") from None
    return out


# ---------------------------------------------------------------------------------------------------- data


def load_report_data(db_path: str | Path) -> ReportData:
    """Read the database's rows, configurations and gate weights; `ValueError` when it holds no sweep rows."""
    store = ResultsStore(db_path, create=False)
    rows, configs = store.rows(), store.sweep_configs()
    by_sweep: dict[str, list[Row]] = defaultdict(list)
    for row in rows:
        by_sweep[row["sweep"]].append(row)
    names = _sweep_order(name for name in by_sweep if name != REFERENCE)
    if not names:
        raise ValueError(f"results database {store.path} holds no sweep results")
    outcomes: dict[str, dict] = defaultdict(dict)
    for (sweep, algo, x, seed), record in store.episodes().items():
        outcomes[sweep][(algo, x, seed)] = record
    sweeps = [sweep_data(name, configs.get(name) or {}, by_sweep[name], outcomes.get(name, {})) for name in names]
    registered_only = [name for name in _sweep_order(configs) if name not in by_sweep and name != REFERENCE]
    return ReportData(db_path=store.path, sweeps=sweeps, references=reference_means(by_sweep.get(REFERENCE, [])),
                      gate=gate_rows(store.gate_weights()), registered_only=registered_only)


def _sweep_order(names: Iterable[str]) -> list[str]:
    """The paper's sweeps in their order, then any others by name."""
    found = set(names)
    return [name for name in SWEEPS if name in found] + sorted(found - set(SWEEPS))


def _algo_order(names: Iterable[str]) -> list[str]:
    """Known algorithms in display order, then unknown ones by name."""
    return ordered({name: {} for name in sorted(set(names))})


def sweep_data(name: str, config: dict[str, Any], rows: list[Row],
               outcomes: Mapping[tuple[str, int, int], dict] | None = None) -> SweepData:
    """Group one sweep's rows into a curve per algorithm and metric (with the cells' per-map records)."""
    algos = _algo_order(row["algo"] for row in rows)
    curves = {algo: {metric: curve(rows, algo, metric) for metric in METRICS} for algo in algos}
    return SweepData(name=name, config=config, rows=rows, algos=algos,
                     xs=sorted({int(row["x"]) for row in rows}), curves=curves, outcomes=dict(outcomes or {}))


def _pair_at(sweep: SweepData, other: str, x: int) -> PairComparison | None:
    """RIL against `other` at x: from the per-map records when every shared seed has them, otherwise paired by
    seed on the per-seed values (no probability of improvement then: it needs the maps)."""
    cells = {(r["algo"], int(r["seed"])): r for r in sweep.rows if int(r["x"]) == x}
    seeds = sorted(seed for algo, seed in cells if algo == SUBJECT and (other, seed) in cells)
    if not seeds:
        return None
    records = [(sweep.outcomes.get((SUBJECT, x, s)), sweep.outcomes.get((other, x, s))) for s in seeds]
    if all(a is not None and b is not None for a, b in records):
        return compare_pair(SUBJECT, other, [a for a, _ in records], [b for _, b in records])
    differences = {m: seed_paired_difference([cells[(SUBJECT, s)].get(m) for s in seeds],
                                             [cells[(other, s)].get(m) for s in seeds], m) for m in CHART_METRICS}
    return PairComparison(SUBJECT, other, differences, (math.nan, math.nan, math.nan), {})


def curve(rows: Sequence[Row], algo: str, metric: str) -> Curve:
    """x -> summary (mean and t-interval over seeds, a rate's clipped to [0, 1]) of `metric` for `algo`; missing
    values dropped."""
    per_x: dict[int, list[float | None]] = defaultdict(list)
    for row in sorted(rows, key=lambda r: (r["x"], r["seed"])):
        if row["algo"] == algo:
            per_x[int(row["x"])].append(row.get(metric))
    return {x: summarise(values, metric_bounds(metric)) for x, values in sorted(per_x.items())}


def _mean(values: Iterable[float | None]) -> float | None:
    """The mean of the present values (None and NaN dropped), None when there is none."""
    present = [float(v) for v in values if v is not None and not math.isnan(float(v))]
    return float(np.mean(present)) if present else None


def reference_means(rows: Sequence[Row]) -> dict[str, dict[str, float | None]]:
    """Reference algo -> metric -> mean over its rows (over seeds for the random policy)."""
    algos = _algo_order(row["algo"] for row in rows)
    return {algo: {metric: _mean(row.get(metric) for row in rows if row["algo"] == algo) for metric in METRICS}
            for algo in algos}


def gate_rows(weights: Sequence[GateWeight]) -> list[GateRow]:
    """Per sweep, at its largest x with gate weights: per near-agent count, the mean over seeds of w."""
    table = []
    for sweep in _sweep_order({w.sweep for w in weights}):
        largest = max(w.x for w in weights if w.sweep == sweep)
        chosen = [w for w in weights if w.sweep == sweep and w.x == largest and w.steps > 0]
        for near in sorted({w.near_agents for w in chosen}):
            cells = sorted((w for w in chosen if w.near_agents == near), key=lambda w: w.seed)
            table.append(GateRow(sweep=sweep, x=largest, near_agents=near, steps=sum(w.steps for w in cells),
                                 summary=summarise([w.mean_weight for w in cells], (0.0, 1.0))))
    return table


# ---------------------------------------------------------------------------------------------------- statistics


def seed_matrix(sweep: SweepData, algo: str, metric: str) -> np.ndarray:
    """`metric` of `algo` as a seeds x points array over the sweep's x values, NaN where missing."""
    cells = {(int(r["seed"]), int(r["x"])): r.get(metric) for r in sweep.rows if r["algo"] == algo}
    seeds = sorted({seed for seed, _ in cells})
    return np.asarray([[np.nan if cells.get((s, x)) is None else float(cells[(s, x)]) for x in sweep.xs]
                       for s in seeds], dtype=np.float64).reshape(len(seeds), len(sweep.xs))


def _is_best(sweep: SweepData, x: int, metric: str) -> bool:
    """Whether RIL's mean at x is at least as good as every other algorithm's mean there."""
    own = sweep.curves[SUBJECT][metric][x]["mean"]
    means = [s["mean"] for s in (sweep.curves[a][metric].get(x) for a in _others(sweep)) if s and s["mean"] is not None]
    return all(own >= m if HIGHER_IS_BETTER[metric] else own <= m for m in means)


def _others(sweep: SweepData) -> list[str]:
    """The algorithms RIL is compared with in a sweep."""
    return [algo for algo in sweep.algos if algo != SUBJECT]


def _compared_points(sweep: SweepData, metric: str) -> list[int]:
    """The x values where RIL and at least one other algorithm have a mean of `metric`."""
    def has(algo: str, x: int) -> bool:
        return (sweep.curves[algo][metric].get(x) or {}).get("mean") is not None
    return [x for x in sweep.xs if has(SUBJECT, x) and any(has(a, x) for a in _others(sweep))]


# ---------------------------------------------------------------------------------------------------- markdown


def _name(metric: str) -> str:
    """A metric as words."""
    return metric.replace("_", " ")


def _direction(metric: str) -> str:
    """"higher" or "lower", whichever is better for `metric`."""
    return "higher" if HIGHER_IS_BETTER[metric] else "lower"


def compact_points(points: Sequence[int], xs: Sequence[int]) -> str:
    """x values as a short list: runs of three or more neighbours in `xs` as "a..b"; "—" when empty."""
    chosen, runs, run = set(points), [], []
    for x in xs:
        if x in chosen:
            run.append(x)
        elif run:
            runs, run = runs + [run], []
    runs += [run] if run else []
    parts = [f"{r[0]}..{r[-1]}" if len(r) >= 3 else ", ".join(map(str, r)) for r in runs]
    return ", ".join(parts) or NONE


def point_verdict(sweep: SweepData, other: str, x: int, metric: str) -> str | None:
    """RIL against `other` at x on `metric`: better, worse, not distinguishable or one seed (None: no pair)."""
    pair = sweep.pair(other, x)
    if pair is None or metric not in pair.differences:
        return None
    found = pair.differences[metric]
    return None if found.seeds == 0 else found.verdict


def significance_lines(sweep: SweepData) -> list[str]:
    """Per other algorithm and chart metric, the x values where RIL is better, worse or not distinguishable
    (paired intervals)."""
    if SUBJECT not in sweep.curves:
        return [f"{label(SUBJECT)} has no results in this sweep."]
    lines = []
    for other in _others(sweep):
        for metric in CHART_METRICS:
            found: dict[str, list[int]] = defaultdict(list)
            for x in sweep.xs:
                result = point_verdict(sweep, other, x, metric)
                if result is not None:
                    found[result].append(x)
            if not found:
                continue
            line = (f"{label(SUBJECT)} vs {label(other)} on {_name(metric)}: better at x = "
                    f"{compact_points(found[BETTER], sweep.xs)}; worse at {compact_points(found[WORSE], sweep.xs)}"
                    f"; not distinguishable at {compact_points(found[UNCLEAR], sweep.xs)}")
            if found[ONE_SEED]:
                line += f"; not tested (one seed) at {compact_points(found[ONE_SEED], sweep.xs)}"
            lines.append(line)
    return lines or ["No other algorithm to compare with."]


def _paired_table(sweep: SweepData) -> str | None:
    """Rows = x; per other algorithm, RIL's paired success difference with its verdict, and P(RIL better)."""
    others = _others(sweep) if SUBJECT in sweep.curves else []
    if not others:
        return None
    header = ["x"]
    for other in others:
        header += [f"success: RIL - {label(other)}", f"P(RIL better than {label(other)})"]
    body = []
    for x in sweep.xs:
        cells = [str(x)]
        for other in others:
            pair = sweep.pair(other, x)
            if pair is None:
                cells += [NONE, NONE]
                continue
            cells += [difference_cell(pair.differences["success_rate"]),
                      NONE if math.isnan(pair.improvement[0]) else improvement_cell(pair.improvement)]
        body.append(cells)
    return markdown_rows(header, body)


def _seed_counts(sweeps: Sequence[SweepData]) -> list[int]:
    """The number of seeds behind every (sweep, algo, x) point."""
    return [seed_count(summary) for sweep in sweeps for metrics in sweep.curves.values()
            for summary in metrics["success_rate"].values()]


def _intro(data: ReportData) -> list[str]:
    """Title, what the numbers are, and the reference lines."""
    counts = _seed_counts(data.sweeps) or [0]
    seeds = f"{min(counts)}" if min(counts) == max(counts) else f"{min(counts)} to {max(counts)}"
    parts = [
        "# Sweeps: RIL against its baselines",
        (f"From `{data.db_path}`. Each point is the mean over {seeds} seeds at that x; intervals are "
        f"{CONFIDENCE:.0%} Student-t intervals of that mean over seeds. RIL and another algorithm differ at a point "
        "when the interval of their paired difference (the same seeds and test maps; a seeds x maps random-effects "
        "model, docs/statistics.md) excludes zero; a point with one seed is not tested. P(RIL better) is the "
        "probability that RIL's episode return on a map beats the other's "
        "for a random pair of their seeds (rliable's probability of improvement). Missing values (time to goal "
        "when no episode succeeded) are left out of the means."),
    ]
    if data.references:
        names = list(data.references)
        body = [[_name(m), *(format_cell({"mean": data.references[n][m]}, m) for n in names)] for m in METRICS]
        parts += ["Reference policies (dashed lines in every figure; mean over their rows):",
                  markdown_rows(["metric", *(label(n) for n in names)], body)]
    else:
        parts.append("No reference rows (expert, random) in the database: the figures have no reference lines.")
    if data.registered_only:
        parts.append("Sweeps registered but without results (skipped): " + ", ".join(data.registered_only) + ".")
    return parts


def _metricmarkdown_rows(sweep: SweepData, metric: str) -> str:
    """Rows = x, columns = algorithms, cells "mean [low, high]"."""
    body = [[str(x), *(format_cell(sweep.curves[a][metric].get(x), metric) for a in sweep.algos)] for x in sweep.xs]
    return markdown_rows(["x", *(label(a) for a in sweep.algos)], body)


def _sweep_section(sweep: SweepData) -> list[str]:
    """One sweep: method, config, a table per metric, its figures and its significance list."""
    axis = sweep.config.get("axis", "x")
    parts = [f"## Sweep `{sweep.name}`: x = {axis}",
             str(sweep.config.get("method", "No method recorded for this sweep.")),
             f"Algorithms: {', '.join(label(a) for a in sweep.algos)}; x = {compact_points(sweep.xs, sweep.xs)}."]
    for metric in METRICS:
        parts += [f"### {_name(metric)} ({_direction(metric)} is better)", _metricmarkdown_rows(sweep, metric)]
    parts.append(" ".join(f"![{_name(m)} vs {axis}]({figure_name(sweep.name, m)})" for m in CHART_METRICS))
    table = _paired_table(sweep)
    if table is not None:
        parts += ["### Paired differences", table]
    parts += ["### Significance", "\n".join(f"- {line}" for line in significance_lines(sweep))]
    parts += ["### Config", "```json\n" + json.dumps(sweep.config, indent=2, sort_keys=True, default=str) + "\n```"]
    return parts


def _iqm_section(sweeps: Sequence[SweepData]) -> list[str]:
    """Per sweep, algorithm and chart metric: the IQM of all its (x, seed) scores with a seed-bootstrap interval."""
    parts = ["## Interquartile mean",
             ("Per sweep and algorithm, the interquartile mean (IQM) of all its (x, seed) scores: sort them, drop "
             "floor(n/4) from each end and average the rest (a plain trim, rliable's definition: scipy's "
             f"`trim_mean` at 0.25). Intervals: {CONFIDENCE:.0%} percentile bootstrap over seeds ({RESAMPLES:,} "
             "resamples), a resampled seed bringing all its x points with it.")]
    for sweep in sweeps:
        body = [[label(a), *(format_cell(_iqm_summary(sweep, a, m), m) for m in CHART_METRICS)] for a in sweep.algos]
        parts += [f"### `{sweep.name}`", markdown_rows(["algorithm", *(_name(m) for m in CHART_METRICS)], body)]
    return parts


def _iqm_summary(sweep: SweepData, algo: str, metric: str) -> Summary:
    """The IQM interval of one algorithm's metric over a sweep, as a summary for `format_cell`."""
    estimate, low, high = bootstrap_iqm(seed_matrix(sweep, algo, metric))
    return {"mean": None if math.isnan(estimate) else estimate, "ci_low": low, "ci_high": high}


def _gate_kept(sweeps: Sequence[SweepData]) -> list[str]:
    """Per sweep, how many RIL cells kept a fitted gate (details["gate_kept"])."""
    lines = []
    for sweep in sweeps:
        flags = [row.get("details", {}).get("gate_kept") for row in sweep.rows if row["algo"] == SUBJECT]
        if flags:
            unknown = sum(flag is None for flag in flags)
            line = (f"`{sweep.name}`: {sum(flag is True for flag in flags)} of {len(flags)} RIL cells kept a fitted "
                    f"gate; {sum(flag is False for flag in flags)} left it untrained (w = 0.5 everywhere)")
            lines.append(line + (f"; {unknown} did not say" if unknown else "") + ".")
    return lines


def _gate_section(data: ReportData) -> list[str]:
    """The gate figure, the numbers behind it, and how often the fitted gate was kept."""
    parts = ["## Gate",
             ("RIL's mean gate weight w on the RL policy (1 - w on the IL policy) by the number of moving agents "
             "within Manhattan distance 2 of the agent, at each sweep's largest x: per count, the mean over seeds "
             "of each seed's mean w over those decisions, with its interval.")]
    if data.gate:
        body = [[f"`{g.sweep}`", str(g.x), str(g.near_agents), str(seed_count(g.summary)), str(g.steps),
                 format_cell(g.summary, "gate_weight")] for g in data.gate]
        parts += [f"![gate weight by near agents]({GATE_FIGURE})",
                  markdown_rows(["sweep", "x", "near agents", "seeds", "decisions", "mean w"], body)]
    else:
        parts.append("No gate weights recorded in the database: no gate figure.")
    kept = _gate_kept(data.sweeps)
    parts.append("\n".join(f"- {line}" for line in kept) if kept else "No RIL cells in the database.")
    return parts


def claim_lines(sweep: SweepData) -> list[str]:
    """Per chart metric: at how many points RIL's mean is the best, and at how many significantly so."""
    if SUBJECT not in sweep.curves or not _others(sweep):
        return [f"Nothing to test: the sweep needs {label(SUBJECT)} and another algorithm."]
    lines, held = [], 0
    for metric in CHART_METRICS:
        points = _compared_points(sweep, metric)
        best = [x for x in points if _is_best(sweep, x, metric)]
        significant = [x for x in points if all(
            point_verdict(sweep, a, x, metric) in (BETTER, None) for a in _others(sweep))]
        held += bool(points) and len(significant) == len(points)
        lines.append(f"{_name(metric)}: {label(SUBJECT)}'s mean is the best (ties count) at {len(best)} of "
                     f"{len(points)} points; significantly better than every other algorithm at {len(significant)} "
                     f"of {len(points)}.")
    lines.append(f"The claim holds significantly at every point for {held} of {len(CHART_METRICS)} metrics.")
    return lines


def _claims_section(sweeps: Sequence[SweepData]) -> list[str]:
    """Per sweep, how far the paper's claim (RIL best on every metric at every point) holds."""
    parts = ["## Claims",
             ("The paper claims RIL is best on every metric at every point of every sweep. Per sweep and metric: at "
             "how many x points RIL's mean is the best of the sweep's algorithms, and at how many its paired "
             "difference from every other algorithm there is better (its interval excludes zero).")]
    for sweep in sweeps:
        parts += [f"### `{sweep.name}`", "\n".join(f"- {line}" for line in claim_lines(sweep))]
    return parts


def report_markdown(data: ReportData) -> str:
    """The whole REPORT.md text."""
    parts = _intro(data)
    for sweep in data.sweeps:
        parts += _sweep_section(sweep)
    parts += _iqm_section(data.sweeps) + _gate_section(data) + _claims_section(data.sweeps)
    return "\n\n".join(parts) + "\n"


# ---------------------------------------------------------------------------------------------------- figures


def _colours(sweeps: Sequence[SweepData]) -> dict[str, str]:
    """One matplotlib colour per algorithm, the same in every figure."""
    return {algo: f"C{i}" for i, algo in enumerate(_algo_order(a for s in sweeps for a in s.algos))}


def _band(axes: Any, xs: list[int], curve_: Curve, colour: str, name: str) -> None:
    """Draw one curve: the means as a line with markers, the interval as a shaded band."""
    points = [(x, s) for x, s in zip(xs, (curve_.get(x) for x in xs)) if s and s["mean"] is not None]
    if not points:
        return
    x_values = [x for x, _ in points]
    axes.plot(x_values, [s["mean"] for _, s in points], marker="o", color=colour, label=name)
    low = [s["mean"] if s.get("ci_low") is None else s["ci_low"] for _, s in points]
    high = [s["mean"] if s.get("ci_high") is None else s["ci_high"] for _, s in points]
    axes.fill_between(x_values, low, high, color=colour, alpha=0.2, linewidth=0)


def line_figure(path: Path, sweep: SweepData, metric: str, references: Mapping[str, Mapping[str, float | None]],
                colours: Mapping[str, str]) -> Path:
    """Write one sweep's figure of one metric: a curve and band per algorithm, dashed reference lines."""
    path = check_writable(path)
    matplotlib.use("Agg")
    figure, axes = plt.subplots(figsize=(5.5, 3.8), dpi=100)
    try:
        for algo in sweep.algos:
            _band(axes, sweep.xs, sweep.curves[algo][metric], colours.get(algo, "C0"), label(algo))
        for i, (name, means) in enumerate(references.items()):
            if means.get(metric) is not None:
                axes.axhline(means[metric], linestyle="--", linewidth=1, label=label(name),
                             color="black" if name == "expert" else "grey" if name == "random" else f"C{i + 5}")
        axis_name = sweep.config.get("axis", "x")
        axes.set(xlabel=axis_name, ylabel=_name(metric))
        axes.set_title(f"{_name(metric)} vs {axis_name} ({_direction(metric)} is better)", fontsize="medium")
        if len(sweep.xs) <= 10:
            axes.set_xticks(sweep.xs)
        axes.legend(fontsize="small")
    except BaseException:
        plt.close(figure)
        raise
    return save_figure(figure, path)


def gate_figure(path: Path, gate: Sequence[GateRow]) -> Path:
    """Write the gate figure: mean w against near moving agents, one line and band per sweep, 0.5 dotted."""
    path = check_writable(path)
    matplotlib.use("Agg")
    figure, axes = plt.subplots(figsize=(5.5, 3.8), dpi=100)
    try:
        for i, sweep in enumerate(_sweep_order({g.sweep for g in gate})):
            rows = [g for g in gate if g.sweep == sweep]
            curve_ = {g.near_agents: g.summary for g in rows}
            _band(axes, sorted(curve_), curve_, f"C{i}", f"{sweep} (x = {rows[0].x})")
        axes.axhline(0.5, linestyle=":", color="grey", linewidth=1, label="w = 0.5")
        axes.set(xlabel="moving agents within distance 2", ylabel="mean gate weight w on RL", ylim=(0.0, 1.0))
        axes.set_title("RIL's gate weight by nearby moving agents", fontsize="medium")
        axes.xaxis.set_major_locator(MaxNLocator(integer=True))
        axes.legend(fontsize="small")
    except BaseException:
        plt.close(figure)
        raise
    return save_figure(figure, path)
