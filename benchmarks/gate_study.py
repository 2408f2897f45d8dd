"""The gate table of docs/results.md from `rilnav compare --gate-study` outputs: per world, the test success of RIL's
parts (RL alone, IL alone, w = 0.5), the counterfactual gate (RIL), the CEM gate on the same parts, the Q-threshold
arbitration, the advantage-weighted mixture and the oracle, each gate's paired difference from the best fixed
policy, the oracle's headroom, the learned gate's crowding slope, and what each gate fit cost; then the same table
for each RIL over other parts (`ril-dqfd`), and every integration's share of RL's action by crowding beside the
oracle's.

    python benchmarks/gate_study.py out/gate/rooms-blind/compare.json out/gate/large-blind/compare.json
    python benchmarks/gate_study.py out/gate/rooms-blind/compare.json --variant mlp=out/gate/rb-mlp/compare.json
    python benchmarks/gate_study.py out/gate/*/compare.json --summary    # one row a world, issue 33's targets

`--variant NAME=compare.json`: RIL of another comparison on the same world, seeds and test maps (e.g. with
`--set gate.hidden=[32]`), paired against the first one's best fixed policy and Q-threshold and measured on its
oracle's maps; refused unless its RIL parts played exactly as the first one's (the same parts, so only the gate
differs).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from rilnav.experiments.gate_study import FIXED, summary
from rilnav.experiments.paired import compare_pair

ROWS = (("ril_rl_part", "RL alone (RIL's part)"), ("ril_il_part", "IL alone (RIL's part)"),
        ("ril_fixed_0.5", "w = 0.5"), ("ril_other_gate", "CEM gate"), ("ril", "counterfactual gate (RIL)"),
        ("threshold", "Q-threshold"), ("advantage-weighted", "advantage-weighted mixture"),
        ("ril_oracle", "oracle (first 100 maps)"))
PART_ROWS = (("rl_part", "RL alone (its part)"), ("il_part", "IL alone (its part)"), ("fixed_0.5", "w = 0.5"),
             ("", "the integration itself"), ("oracle", "oracle (first 100 maps)"))


def cell(summary: dict) -> str:
    return f"{summary['mean']:.3f} [{summary['ci_low']:.3f}, {summary['ci_high']:.3f}]"


def signed(difference: dict) -> str:
    if difference["ci_low"] is None:
        return f"{difference['difference']:+.3f}"
    return f"{difference['difference']:+.3f} [{difference['ci_low']:+.3f}, {difference['ci_high']:+.3f}]"


def world_table(path: Path) -> list[str]:
    document = json.loads(path.read_text())
    rows = document["per_seed"]
    out = _ril_lines(document, path) if FIXED[0] in document["ablations"] else \
        [f"### {path.parent.name} ({len(rows)} seeds, without RIL)"]
    for other, label in (("threshold", "the Q-threshold"), ("dqfd", "DQfD")):  # issue 33's two bars
        if other not in rows[0]["outcomes"]:
            continue
        against = [f"{name} {signed(_paired_success(rows, name, other))}" for name in
                   ("ril", "advantage-weighted", "threshold", "ril-dqfd", "ibrl-switch", "ril_other_gate")
                   if name in rows[0]["outcomes"] and name != other]
        out += ["", f"Minus {label}, paired on all test maps: " + "; ".join(against) + "."]
    for name, table in document.get("gates_of_parts", {}).items():
        out += ["", *_parts_table(name, table, rows)]
    if document.get("switching"):
        out += ["", *_switching_table(document)]
    return out


def _ril_lines(document: dict, path: Path) -> list[str]:
    """The gate table of RIL's parts, the oracle's headroom, the learned gate's analysis and the fits' costs."""
    gate = summary(document["per_seed"], document["results"], document["ablations"])  # (as this version computes it)
    seeds = len(document["per_seed"])
    out = [f"### {path.parent.name} ({seeds} seeds)", "",
           "| policy | success [95% CI over seeds] | minus the best fixed, paired | seed intervals disjoint above |",
           "|---|---:|---:|:---:|"]
    for key, label in ROWS:
        if key not in gate["success"]:
            continue
        difference = gate["against_best_fixed"].get(key)
        paired = signed(difference) if difference else ("(best fixed)" if key == gate["best_fixed"] else "")
        disjoint = {True: "yes", False: "no"}.get(gate["disjoint_above_best_fixed"].get(key), "")
        out.append(f"| {label} | {cell(gate['success'][key])} | {paired} | {disjoint} |")
    if "headroom" in gate:
        out += ["", f"Oracle headroom over {gate['best_fixed']} on its {gate['headroom']['maps']} maps: "
                    f"{signed(gate['headroom'])}; the learned gate gains {gate['gained_on_oracle_maps']:+.3f} there"
                    + (f" ({gate['closed_share']:.0%} of it)." if gate.get("closed_share") is not None else ".")]
        by_gate = gate.get("by_gate_on_oracle_maps", {})
        if by_gate:
            out.append("On those maps, each gate's gain over it (share of the headroom): " + "; ".join(
                f"{name} {found['gained']:+.3f}"
                + (f" ({found['closed_share']:.0%})" if found["closed_share"] is not None else "")
                for name, found in by_gate.items()) + ".")
    analysis = gate.get("analysis", {})
    if analysis:
        slope = analysis["crowding_slope"]
        intervals = ", ".join("n/a" if i is None else f"[{i[0]:+.3f}, {i[1]:+.3f}]"
                              for i in analysis["crowding_intervals"])
        crowding = "w per nearby moving agent: not measured (this world does not say where its movers are)"
        if slope["mean"] is not None:
            crowding = (f"w per nearby moving agent {slope['mean']:+.4f} (seeds' slopes "
                        f"{', '.join(f'{v:+.4f}' for v in slope['per_seed'])}; their bootstrap intervals {intervals})")
        confidence = analysis["confidence_slope"]["mean"]
        out += ["", f"Learned gate: {crowding}; w per unit of IL's confidence "
                    f"{'n/a' if confidence is None else format(confidence, '+.3f')}; RL and IL disagree on "
                    f"{analysis['disagreement_share']['mean']:.0%} of states, where the policy takes RL's action "
                    f"{analysis['follows_rl_share']['mean']:.0%} and IL's {analysis['follows_il_share']['mean']:.0%} "
                    "of the time."]
    fits = [_ril_gate_seconds(path.parent / "runs" / f"seed{row['seed']}" / "ril") for row in document["per_seed"]]
    cem = [row.get("other_method", {}).get("seconds") for row in document["per_seed"]]
    oracle = [row.get("oracle", {}) for row in document["per_seed"]]
    kept = [row["gate_kept"] for row in document["per_seed"]]
    out += ["", f"Kept gate per seed: {', '.join(kept)}. Fit seconds per seed, counterfactual: "
                f"{', '.join(f'{s:.0f}' for s in fits if s is not None)}; CEM: "
                f"{', '.join(f'{s:.0f}' for s in cem if s is not None)}. Oracle per seed: "
                + "; ".join(f"{o.get('disagreements', 0)} disagreements, {o.get('episodes_played', 0)} episodes, "
                            f"{o.get('seconds', 0):.0f} s, over {o.get('base', 'fixed_0.5')}" for o in oracle) + "."]
    return out


def _paired_success(rows: list[dict], subject: str, other: str) -> dict:
    """Subject minus other in success over the seeds' rows, paired on their test maps."""
    comparison = compare_pair(subject, other, [row["outcomes"][subject] for row in rows],
                              [row["outcomes"][other] for row in rows])
    return comparison.differences["success_rate"].to_dict()


def _parts_table(name: str, gate: dict, rows: list[dict]) -> list[str]:
    """The gate table of an integration with parts of its own: its parts, itself and the oracle between its parts."""
    out = [f"{name}, between its own parts:", "",
           "| policy | success [95% CI over seeds] | minus the best fixed, paired |", "|---|---:|---:|"]
    for what, label in PART_ROWS:
        key = f"{name}_{what}" if what else name
        if key not in gate["success"]:
            continue
        difference = gate["against_best_fixed"].get(key)
        paired = signed(difference) if difference else ("(best fixed)" if key == gate["best_fixed"] else "")
        out.append(f"| {label} | {cell(gate['success'][key])} | {paired} |")
    bases = [row.get(f"{name}_oracle", {}).get("base") for row in rows]
    if any(bases):
        out += ["", f"The oracle improved on, per seed: {', '.join(base or 'fixed_0.5' for base in bases)}."]
    if "headroom" in gate:
        out += ["", f"Oracle headroom over {gate['best_fixed']}: {signed(gate['headroom'])}; {name} gains "
                    f"{gate['gained_on_oracle_maps']:+.3f} there"
                    + (f" ({gate['closed_share']:.0%} of it)." if gate.get("closed_share") is not None else ".")]
    return out


def _switching_table(document: dict) -> list[str]:
    """Each integration's share of RL's action where its parts disagree, by movers near, and its slope."""
    levels = ("0", "1", "2+")
    out = ["| integration | RL's action at 0 / 1 / 2+ movers near (mean over seeds) | slope per mover [95% CI] | "
           "the oracle decides for RL at 0 / 1 / 2+ |", "|---|---:|---:|---:|"]
    for name, table in document["switching"].items():
        shares = " / ".join(f"{table['rl_share'][level]['mean']:.2f}" if level in table["rl_share"] else "-"
                            for level in levels)
        slope = table["slope"]
        oracle = document.get("switching_oracle", {}).get(name, {})
        decided = " / ".join(f"{oracle[level]:.2f}" if level in oracle else "-" for level in levels)
        out.append(f"| {name} | {shares} | {_maybe(slope)} | {decided} |")
    return out


def _maybe(summary: dict) -> str:
    if summary["mean"] is None:
        return "n/a"
    if summary["ci_low"] is None:
        return f"{summary['mean']:+.3f}"
    return f"{summary['mean']:+.3f} [{summary['ci_low']:+.3f}, {summary['ci_high']:+.3f}]"


def _ril_gate_seconds(run_dir: Path) -> float | None:
    """The gate fit's seconds from a RIL run directory's metrics (None if the run was not saved)."""
    metrics = run_dir / "metrics.json"
    return json.loads(metrics.read_text())["gate_training"]["seconds"] if metrics.is_file() else None


def variant_lines(base_path: Path, name: str, path: Path) -> list[str]:
    """RIL of `path` against `base_path`'s best fixed policy, Q-threshold and oracle, paired on the same maps."""
    base, other = json.loads(base_path.read_text()), json.loads(path.read_text())
    for key in ("ril_rl_part", "ril_il_part"):
        if [row["outcomes"][key] for row in base["per_seed"]] != [row["outcomes"][key] for row in other["per_seed"]]:
            raise SystemExit(f"{path}: RIL's {key} did not play as in {base_path}: not the same parts")
    gate = summary(base["per_seed"], base["results"], base["ablations"])
    records = [row["outcomes"]["ril"] for row in other["per_seed"]]
    out = [f"RIL with the {name} gate ({path}), on the same parts:"]
    for against in (gate["best_fixed"], "threshold", "ril"):
        if against not in base["per_seed"][0]["outcomes"]:
            continue
        paired = compare_pair(name, against, records, [row["outcomes"][against] for row in base["per_seed"]])
        out.append(f"- minus {against}: {signed(paired.differences['success_rate'].to_dict())} "
                   f"({paired.differences['success_rate'].verdict})")
    if "headroom" in gate:
        maps = gate["headroom"]["maps"]
        first = [{k: v[:maps] for k, v in record.items()} for record in records]
        best = [{k: v[:maps] for k, v in row["outcomes"][gate["best_fixed"]].items()} for row in base["per_seed"]]
        gained = compare_pair(name, gate["best_fixed"], first, best).differences["success_rate"].difference
        share = gained / gate["headroom"]["difference"] if gate.get("closed_share") is not None else None
        out.append(f"- on the oracle's {maps} maps it gains {gained:+.3f} over {gate['best_fixed']}, against a "
                   f"headroom of {gate['headroom']['difference']:+.3f}"
                   + (f" ({share:.0%} of it)" if share is not None else "") + ".")
    kept = [row["gate_kept"] for row in other["per_seed"]]
    out.append(f"- kept gate per seed: {', '.join(kept)}.")
    return out


INTEGRATIONS = (("ril", "RIL"), ("ril_other_gate", "CEM"), ("threshold", "Q-threshold"),
                ("advantage-weighted", "advantage-weighted"))
"""The integrations of RIL's parts, whose share of the oracle's headroom the summary gives."""
RIL_ENTRIES = (("ril", "RIL"), ("ril-dqfd", "RIL over DQfD"), ("advantage-weighted", "advantage-weighted"))


def summary_rows(path: Path) -> tuple[list[str], list[str]]:
    """One world's row of each summary table: the headroom between RIL's parts and what each integration takes of
    it (issue 33's first target), and each RIL entry against the best learner of the run and against DQfD."""
    document = json.loads(path.read_text())
    rows, gate = document["per_seed"], summary(document["per_seed"], document["results"], document["ablations"])
    outcomes = rows[0]["outcomes"]
    by_gate = gate.get("by_gate_on_oracle_maps", {})
    shares = [f"{label} {by_gate[key]['closed_share']:.0%}" if by_gate.get(key, {}).get("closed_share") is not None
              else f"{label} {by_gate[key]['gained']:+.3f}" for key, label in INTEGRATIONS if key in by_gate]
    taken = [key for key, _ in INTEGRATIONS if key in by_gate]
    best_gate = max(taken, key=lambda key: by_gate[key]["gained"]) if taken else None
    against_threshold = (signed(_paired_success(rows, best_gate, "threshold"))
                         if best_gate not in (None, "threshold") and "threshold" in outcomes else "")
    parts = gate["best_fixed"].removeprefix("ril_")
    first = [path.parent.name, parts, signed(gate["headroom"]) if "headroom" in gate else "-", "; ".join(shares),
             f"{dict(INTEGRATIONS)[best_gate]}: {against_threshold}" if against_threshold
             else ("the Q-threshold itself" if best_gate == "threshold" else "-")]
    learners = list(rows[0]["metrics"])
    mean = {name: float(np.mean([row["metrics"][name]["success_rate"] for row in rows])) for name in learners}
    best = max(learners, key=mean.get)
    against_best = [f"{label} " + ("(best)" if key == best else signed(_paired_success(rows, key, best)))
                    for key, label in RIL_ENTRIES if key in outcomes]
    against_dqfd = [f"{label} {signed(_paired_success(rows, key, 'dqfd'))}" for key, label in RIL_ENTRIES
                    if key in outcomes and "dqfd" in outcomes]
    second = [path.parent.name, f"{best} {mean[best]:.3f}", "; ".join(against_best), "; ".join(against_dqfd)]
    return first, second


def summary_tables(paths: list[Path]) -> list[str]:
    rows = [summary_rows(path) for path in paths]
    table = ["| world | best fixed of RIL's parts | oracle's headroom over it (first 100 maps) | share of it taken |"
             " best of them − Q-threshold, paired |", "|---|---|---:|---|---|"]
    table += [f"| {' | '.join(first)} |" for first, _ in rows]
    table += ["", "| world | best learner of the run | each RIL entry − the best, paired | − DQfD, paired |",
              "|---|---|---|---|"]
    return table + [f"| {' | '.join(second)} |" for _, second in rows]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("documents", nargs="+", type=Path, help="compare.json files of --gate-study runs")
    parser.add_argument("--variant", action="append", default=[], metavar="NAME=PATH",
                        help="RIL of another comparison on the same parts, against the first document's")
    parser.add_argument("--summary", action="store_true", help="one row a world, over all the documents")
    args = parser.parse_args()
    if args.summary:
        print("\n".join(summary_tables(args.documents)))
        return
    for path in args.documents:
        print("\n".join(world_table(path)) + "\n")
    for item in args.variant:
        name, _, path = item.partition("=")
        print("\n".join(variant_lines(args.documents[0], name, Path(path))) + "\n")


if __name__ == "__main__":
    main()
