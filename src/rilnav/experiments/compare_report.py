"""Rendering of a comparison (algorithm -> metric -> summary): tables, significance sentences, a markdown
report and a bar chart, kept apart from running the comparison (matplotlib only inside `bar_chart`)."""

from __future__ import annotations

import io
import json
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from rilnav.atomic import atomic_write, check_writable
from rilnav.experiments.stats import CONFIDENCE, Summary, intervals_disjoint

Results = Mapping[str, Mapping[str, Summary]]
"""Algorithm name -> metric name -> summary (as made by `stats.summarise`)."""

REFERENCE_LABELS = {"expert": "expert", "random": "random", "ril_rl_part": "RIL's RL part (fine-tuned)",
                    "ril_il_part": "RIL's IL part (after DAgger)", "ril_fixed_0.5": "RIL with w fixed at 0.5"}
"""Display labels of the reference policies and RIL's ablations (the algorithms' own come from the registry)."""


def labels() -> dict[str, str]:
    """Display labels of the registered algorithms (registry order), then the references, in display order."""
    from rilnav.agents import registry

    return {**{name: registry.get(name).label for name in registry.names()}, **REFERENCE_LABELS}
METRICS = (
    "success_rate", "collision_rate", "average_reward", "time_to_goal_steps", "time_to_goal_seconds", "timeout_rate"
)
CHART_METRICS = ("success_rate", "collision_rate", "average_reward", "time_to_goal_steps")
"""The paper's four metrics, one chart panel each."""
HIGHER_IS_BETTER = {
    "success_rate": True, "collision_rate": False, "average_reward": True,
    "time_to_goal_steps": False, "time_to_goal_seconds": False, "timeout_rate": False,
}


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


def verdict(subject: Summary | None, other: Summary | None, metric: str) -> str | None:
    """"better", "worse", "not significant" or "one seed" for subject vs other on `metric` (significant: the 95%
    intervals are disjoint); None when either has no value."""
    if subject is None or other is None or subject.get("mean") is None or other.get("mean") is None:
        return None
    if min(seed_count(subject), seed_count(other)) < 2:
        return "one seed"
    if not intervals_disjoint(subject, other):
        return "not significant"
    return "better" if (subject["mean"] > other["mean"]) == HIGHER_IS_BETTER[metric] else "worse"


def significance_lines(
    results: Results,
    subject: str = "ril",
    others: Sequence[str] = ("rl", "il"),
    metrics: Sequence[str] = ("success_rate", "collision_rate"),
) -> list[str]:
    """One sentence per (other, metric): better, worse or not significant, by disjointness of the intervals."""
    level = f"{CONFIDENCE:.0%}"
    lines = []
    for other in others:
        for metric in metrics:
            a, b = results.get(subject, {}).get(metric), results.get(other, {}).get(metric)
            found = verdict(a, b, metric)
            if found is None:
                continue
            head = f"{label(subject)} vs {label(other)} on {metric.replace('_', ' ')}"
            values = f"({format_cell(a, metric)} vs {format_cell(b, metric)})"
            if found == "one seed":
                order = "higher" if a["mean"] > b["mean"] else "lower" if a["mean"] < b["mean"] else "equal"
                lines.append(f"{head}: {order} {values}; one seed only, so no interval and no significance test.")
            elif found == "not significant":
                lines.append(f"{head}: not significant: the {level} intervals overlap {values}.")
            else:
                lines.append(f"{head}: {label(subject)} {found}, {level} intervals do not overlap {values}.")
    return lines


def seed_count(summary: Summary | None) -> int:
    """How many seeds have a value in a summary."""
    return sum(value is not None for value in (summary or {}).get("per_seed", []))


def _seed_total(results: Results) -> int:
    subject = results.get("ril", {}).get("success_rate")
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
    ablations: Results | None = None,
) -> Path:
    """Write the markdown report (table, significance, notes, images, config), atomically."""
    path = check_writable(path)
    significance = significance_lines(results)
    parts = [
        f"# {title}",
        f"Results over {_seed_total(results)} seeds. Intervals are {CONFIDENCE:.0%} percentile bootstrap intervals"
        + " of the mean over seeds.",
        markdown_table(results),
        "## Significance",
        "\n".join(f"- {line}" for line in significance) or "No pairs to compare.",
    ]
    if ablations:
        parts += ["## Where RIL's gain comes from",
                  "RIL's parts on the same test maps: its RL and IL policies alone after their validation-map "
                  "fine-tuning, and its mixture with the gate replaced by w = 0.5.", markdown_table(ablations)]
    if notes:
        parts += ["## Notes", "\n".join(f"- {note}" for note in notes)]
    if chart is not None:
        parts.append(f"![Metrics by algorithm]({chart})")
    if gif is not None:
        parts.append(f"![An episode]({gif})")
    parts += ["## Config", "```json\n" + json.dumps(config, indent=2) + "\n```"]
    with atomic_write(path) as file:
        file.write(("\n\n".join(parts) + "\n").encode("utf-8"))
    return path


def bar_chart(path: str | Path, results: Results) -> Path:
    """Write a PNG of the four chart metrics, a bar per algorithm with its interval as an error bar."""
    path = check_writable(path)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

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
            axis.set_xticks(range(len(names)), [label(n) for n in names])
            axis.set_xlim(-0.6, len(names) - 0.4)
            direction = "higher" if HIGHER_IS_BETTER[metric] else "lower"
            axis.set_title(f"{metric.replace('_', ' ')} ({direction} is better)")
    except BaseException:
        plt.close(figure)
        raise
    return save_figure(figure, path)


def save_figure(figure: Any, path: Path) -> Path:
    """Render a matplotlib figure to PNG in memory, close it, then write the bytes atomically."""
    import matplotlib.pyplot as plt

    try:
        figure.tight_layout()
        buffer = io.BytesIO()
        figure.savefig(buffer, format="png")
    finally:
        plt.close(figure)
    with atomic_write(path) as file:
        file.write(buffer.getvalue())
    return path
