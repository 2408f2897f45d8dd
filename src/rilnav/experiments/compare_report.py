"""Rendering of a comparison (algorithm -> metric -> summary): tables, the paired comparisons' table and
sentences, a markdown report and a bar chart, kept apart from running the comparison (matplotlib only inside
`bar_chart`)."""

from __future__ import annotations

import io
import json
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib
import matplotlib.pyplot as plt

from rilnav.agents import registry
from rilnav.agents.registry import RIL
from rilnav.atomic import atomic_write, check_writable
from rilnav.experiments.paired import ONE_SEED, PAIRED_METRICS, PairComparison, PairedDifference
from rilnav.experiments.stats import CONFIDENCE, Summary
from rilnav.rollout import HIGHER_IS_BETTER

Results = Mapping[str, Mapping[str, Summary]]
"""Algorithm name -> metric name -> summary (as made by `stats.summarise`)."""

REFERENCE_LABELS = {"expert": "expert", "random": "random", "ril_rl_part": "RIL's RL part (fine-tuned)",
                    "ril_il_part": "RIL's IL part (after DAgger)", "ril_fixed_0.5": "RIL with w fixed at 0.5",
                    "ril_other_gate": "RIL's parts, gate fitted by the other method",
                    "ril_oracle": "oracle gate (analysis, first 100 test maps)"}
"""Display labels of the reference policies and RIL's ablations (the algorithms' own come from the registry)."""


def labels() -> dict[str, str]:
    """Display labels of the registered algorithms (registry order), then the references and the ablations of RIL
    and of every RIL over other parts, in display order."""
    parts = {f"{name}_{what}": registry.get(name).label + ending for name in registry.integrations_with_parts()
             for what, ending in PART_ENDINGS.items()}
    return {**{name: registry.get(name).label for name in registry.names()}, **REFERENCE_LABELS, **parts}


PART_ENDINGS = {"rl_part": "'s RL part (fine-tuned)", "il_part": "'s IL part (after DAgger)",
                "fixed_0.5": " with w fixed at 0.5", "oracle": "'s oracle gate (analysis, first 100 test maps)"}
"""The labels of a RIL over other parts' ablations, after its own label (`gate_study.part_key`)."""
METRICS = (
    "success_rate", "collision_rate", "average_reward", "time_to_goal_steps", "time_to_goal_seconds", "timeout_rate"
)
CHART_METRICS = ("success_rate", "collision_rate", "average_reward", "time_to_goal_steps")
"""The paper's four metrics, one chart panel each."""


def label(name: str) -> str:
    """The display label of an algorithm (its own name when unknown)."""
    return labels().get(name, name)


def ordered(results: Results) -> list[str]:
    """The algorithms present: known ones in display order, then unknown ones in their given order."""
    known = labels()
    return [n for n in known if n in results] + [n for n in results if n not in known]


def _number(value: float, metric: str) -> str:
    return f"{value:.1e}" if metric == "time_to_goal_seconds" else f"{value:.3f}"


def format_cell(summary: Summary | None, metric: str) -> str:
    """"mean [low, high]", just the mean for a zero-width interval, "-" when missing."""
    if summary is None or summary.get("mean") is None:
        return "-"
    mean, low, high = summary["mean"], summary.get("ci_low"), summary.get("ci_high")
    if low is None or high is None or low == high:
        return _number(mean, metric)
    return f"{_number(mean, metric)} [{_number(low, metric)}, {_number(high, metric)}]"


def _rows(results: Results) -> list[list[str]]:
    body = [[label(n), *(format_cell(results[n].get(m), m) for m in METRICS)] for n in ordered(results)]
    return [["algorithm", *METRICS], *body]


def format_table(results: Results) -> str:
    """A plain-text table for the terminal: one row per algorithm, one aligned column per metric."""
    rows = _rows(results)
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(cell.ljust(width) for cell, width in zip(row, widths)).rstrip() for row in rows]
    lines.insert(1, "  ".join("-" * width for width in widths))
    return "\n".join(lines)


def markdown_table(results: Results) -> str:
    """The same table in GitHub markdown."""
    header, *body = _rows(results)
    return markdown_rows(header, body)


def markdown_rows(header: Sequence[str], body: Iterable[Sequence[str]]) -> str:
    """A GitHub markdown table, first column left-aligned, the others right-aligned."""
    lines = ["| " + " | ".join(header) + " |", "|---|" + "---:|" * (len(header) - 1)]
    return "\n".join(lines + ["| " + " | ".join(row) + " |" for row in body])


def _signed(value: float | None, metric: str) -> str:
    if value is None:
        return "-"
    return f"{value:+.1e}" if metric == "time_to_goal_seconds" else f"{value:+.3f}"


def difference_text(difference: PairedDifference) -> str:
    """"+0.045 [+0.030, +0.060]": the paired difference and its interval (just the difference without one)."""
    value = _signed(difference.difference, difference.metric)
    if difference.ci_low is None or difference.ci_high is None:
        return value
    low, high = _signed(difference.ci_low, difference.metric), _signed(difference.ci_high, difference.metric)
    return f"{value} [{low}, {high}]"


def difference_cell(difference: PairedDifference) -> str:
    """"+0.045 [+0.030, +0.060] better": the difference, its interval and the verdict."""
    if difference.ci_low is None or difference.ci_high is None:
        return f"{difference_text(difference)} ({difference.verdict})"
    return f"{difference_text(difference)} {difference.verdict}"


def improvement_cell(improvement: Sequence[float]) -> str:
    p, low, high = improvement
    return f"{p:.3f} [{low:.3f}, {high:.3f}]"


def paired_table(paired: Sequence[Mapping[str, Any]]) -> str:
    """One row per pair: the paired difference per metric with its verdict, P(subject better) on the episode
    return, and the smallest success difference 5 and 10 seeds would detect."""
    comparisons = [PairComparison.from_dict(record) for record in paired]
    header = ["pair", *(m.replace("_", " ") for m in PAIRED_METRICS), "P(better), on return",
              "detectable success difference (5 / 10 seeds)"]
    body = []
    for pair in comparisons:
        detectable = " / ".join(f"{pair.detectable[n]:.3f}" for n in sorted(pair.detectable)) or "-"
        body.append([f"{label(pair.subject)} vs {label(pair.other)}",
                     *(difference_cell(pair.differences[m]) for m in PAIRED_METRICS),
                     improvement_cell(pair.improvement), detectable])
    return markdown_rows(header, body)


def paired_lines(paired: Sequence[Mapping[str, Any]], metrics: Sequence[str] = ("success_rate", "collision_rate")
                 ) -> list[str]:
    """One sentence per (pair, metric): better, worse or not distinguishable, from the paired interval."""
    lines = []
    for pair in (PairComparison.from_dict(record) for record in paired):
        for metric in metrics:
            found = pair.differences[metric]
            head = f"{label(pair.subject)} vs {label(pair.other)} on {metric.replace('_', ' ')}"
            if found.verdict == ONE_SEED:
                lines.append(f"{head}: {_signed(found.difference, metric)} on one seed, so not tested.")
            else:
                lines.append(f"{head}: {found.verdict}, {difference_text(found)} "
                             f"({found.seeds} seeds x {found.maps} maps, paired).")
    return lines


PAIRED_TEXT = (
    f"Each pair played the same test maps on the same seeds. A cell is the mean of the per-map difference (first "
    f"minus second) with its {CONFIDENCE:.0%} interval from a seeds x maps random-effects model, and the verdict "
    "that interval gives: better, worse or not distinguishable. Time to goal compares the maps both solved. "
    "P(better) is the probability that the first policy's return on a map beats the second's, for a random pair "
    "of their seeds (ties count one half; rliable's probability of improvement). The last column is the smallest "
    "success difference that 5 or 10 seeds would detect with 80% power at this spread (docs/statistics.md).")


def seed_count(summary: Summary | None) -> int:
    """How many seeds have a value in a summary."""
    return sum(value is not None for value in (summary or {}).get("per_seed", []))


def _seed_total(results: Results) -> int:
    subject = results.get(RIL, {}).get("success_rate")
    if subject is not None:
        return len(subject["per_seed"])
    return max((len(s["per_seed"]) for metrics in results.values() for s in metrics.values()), default=0)


def write_markdown(
    path: str | Path,
    results: Results,
    *,
    title: str,
    config: Mapping[str, Any],
    notes: Sequence[str] = (),
    chart: str | None = None,
    gif: str | None = None,
    gate_map: str | None = None,
    ablations: Results | None = None,
    paired: Sequence[Mapping[str, Any]] | None = None,
) -> Path:
    """Write the markdown report (table, paired comparisons, notes, images, config), atomically."""
    path = check_writable(path)
    parts = [
        f"# {title}",
        f"Results over {_seed_total(results)} seeds. Intervals are {CONFIDENCE:.0%} Student-t intervals of the "
        "mean over seeds (docs/statistics.md).",
        markdown_table(results),
        "## Paired comparisons",
    ]
    if paired:
        parts += [PAIRED_TEXT, paired_table(paired), "\n".join(f"- {line}" for line in paired_lines(paired))]
    else:
        parts.append("No pairs to compare.")
    if ablations:
        parts += ["## Where RIL's gain comes from",
                  "RIL's parts on the same test maps: its RL and IL policies alone after their validation-map "
                  "fine-tuning, its mixture with the gate replaced by w = 0.5, and (with `--gate-study`) the two "
                  "with a gate fitted by the other method and with the oracle gate.", markdown_table(ablations)]
    if notes:
        parts += ["## Notes", "\n".join(f"- {note}" for note in notes)]
    if chart is not None:
        parts.append(f"![Metrics by algorithm]({chart})")
    if gif is not None:
        parts.append(f"![An episode]({gif})")
    if gate_map is not None:
        parts.append(f"![The gate's weight on RL where the agent went, one test episode]({gate_map})")
    parts += ["## Config", "```json\n" + json.dumps(config, indent=2) + "\n```"]
    with atomic_write(path) as file:
        file.write(("\n\n".join(parts) + "\n").encode("utf-8"))
    return path


def bar_chart(path: str | Path, results: Results) -> Path:
    """Write a PNG of the four chart metrics, a bar per algorithm with its interval as an error bar."""
    path = check_writable(path)
    matplotlib.use("Agg")
    names = ordered(results)
    figure, axes = plt.subplots(2, 2, figsize=(9, 6.5), dpi=100)
    try:
        for axis, metric in zip(axes.flat, CHART_METRICS):
            for i, name in enumerate(names):
                summary = results[name].get(metric) or {}
                mean, low, high = summary.get("mean"), summary.get("ci_low"), summary.get("ci_high")
                if mean is None:
                    continue
                error = None if low is None or high is None else [[max(mean - low, 0.0)], [max(high - mean, 0.0)]]
                axis.bar(i, mean, yerr=error, capsize=4, color=f"C{i}")
            axis.set_xticks(range(len(names)), [label(n) for n in names], rotation=30 if len(names) > 5 else 0,
                            ha="right" if len(names) > 5 else "center")
            axis.set_xlim(-0.6, len(names) - 0.4)
            direction = "higher" if HIGHER_IS_BETTER[metric] else "lower"
            axis.set_title(f"{metric.replace('_', ' ')} ({direction} is better)")
    except BaseException:
        plt.close(figure)
        raise
    return save_figure(figure, path)


def save_figure(figure: Any, path: Path) -> Path:
    """Render a matplotlib figure to PNG in memory, close it, then write the bytes atomically."""
    try:
        figure.tight_layout()
        buffer = io.BytesIO()
        figure.savefig(buffer, format="png")
    finally:
        plt.close(figure)
    with atomic_write(path) as file:
        file.write(buffer.getvalue())
    return path
