"""What a gate between RIL's RL and IL parts gains in a comparison: the learned gate, the Q-threshold arbitration
and the oracle against the best fixed policy (RL alone, IL alone or w = 0.5, whichever has the highest mean test
success), and the gate analysis of each seed (`gate_analysis`). `compare` calls `seed_extras` in each seed's
worker and `summary` on the rows.
"""

from __future__ import annotations

from dataclasses import asdict, replace
from typing import Any

import numpy as np

from rilnav.agents.base.validation_maps import GATE_FIT, SELECTION
from rilnav.agents.integration.gate import IntegratedPolicy, gate_for
from rilnav.agents.integration.gate_config import GateConfig
from rilnav.agents.integration.gate_fit import train_gate
from rilnav.agents.registry import RIL, Role, with_role
from rilnav.evaluate import run_episodes
from rilnav.experiments.gate_analysis import analyse_gate
from rilnav.experiments.oracle import oracle_outcomes
from rilnav.experiments.paired import compare_pair
from rilnav.experiments.stats import summarise
from rilnav.worlds import World

FIXED = ("ril_rl_part", "ril_il_part", "ril_fixed_0.5")
"""The fixed policies between RIL's parts: RL alone, IL alone, the even mixture."""
ORACLE = "ril_oracle"
OTHER_METHOD = "ril_other_gate"
"""RIL's parts with a gate fitted by the other method (CEM where RIL used counterfactual training)."""
ANALYSIS_MAPS = 200
"""Test maps the gate analysis plays (its slopes' intervals come from a bootstrap over these episodes)."""
ORACLE_MAPS = 100
"""Test maps the oracle plays (the first ones; it costs 32 to 128 episodes per disagreement state), and on which
its headroom is measured against the other policies' outcomes there."""


def seed_extras(ril: Any, world: World, maps: np.ndarray, study: bool, seed: int) -> tuple[dict, dict]:
    """(with `study`: the test outcomes of the oracle, keyed `ORACLE`, and of a gate fitted by the other method
    on the same parts, keyed `OTHER_METHOD`; details for the seed's row: the gate analysis, and with `study` the
    oracle's log and the other fit's log)."""
    details: dict[str, Any] = {"gate_analysis": analyse_gate(ril, world, maps[:ANALYSIS_MAPS]).to_dict()}
    episodes = {}
    if study:
        episodes[ORACLE], log = oracle_outcomes(ril.rl, ril.il, world, maps[:ORACLE_MAPS], ril.temperature)
        details["oracle"] = log.to_dict()
        other, details["other_method"] = refit(ril, world, seed)
        episodes[OTHER_METHOD] = run_episodes(other, world, maps)
    return episodes, details


def refit(ril: Any, world: World, seed: int) -> tuple[Any, dict]:
    """RIL's parts with a fresh gate fitted by the method RIL did not use (CEM for counterfactual and back), on
    the same maps with the same sizes: the two methods compared on one pair of policies."""
    config = GateConfig(**ril.algo_config["gate"])
    config = replace(config, method="cem" if config.method == "counterfactual" else "counterfactual")
    policy = IntegratedPolicy(ril.rl, ril.il, gate_for(ril.rl, ril.il), ril.temperature)
    log = train_gate(policy, world, GATE_FIT.maps(world, seed, config.train_maps),
                     SELECTION.maps(world, seed, config.selection_maps), config, seed=seed)
    return policy, {key: value for key, value in asdict(log).items() if key != "references"}


def best_fixed(ablations: dict[str, dict]) -> str:
    """The fixed policy with the highest mean test success (ties: the order of `FIXED`)."""
    return max(FIXED, key=lambda name: (ablations[name]["success_rate"]["mean"], -FIXED.index(name)))


def disjoint(upper: dict, lower: dict) -> bool:
    """`upper`'s 95% interval over seeds lies wholly above `lower`'s (never with one seed: no interval)."""
    if len(upper["per_seed"]) < 2 or upper["ci_low"] is None or lower["ci_high"] is None:
        return False
    return upper["ci_low"] > lower["ci_high"]


def summary(per_seed: list[dict], results: dict, ablations: dict) -> dict:
    """The gate table of a comparison with RIL: each gate's success against the best fixed policy (paired on the
    shared maps, and whether the seed intervals are disjoint), the oracle's headroom and the share of it the
    learned gate closes, and the gate analysis over seeds."""
    best = best_fixed(ablations)
    table = {name: ablations[name]["success_rate"] for name in (*FIXED, OTHER_METHOD, ORACLE) if name in ablations}
    integrations = with_role(Role.INTEGRATION)
    table |= {name: results[name]["success_rate"] for name in (RIL, *integrations) if name in results}
    gates = [name for name in (RIL, OTHER_METHOD, *integrations, ORACLE) if name in table]
    paired = {name: _paired(per_seed, name, best) for name in gates}
    out: dict[str, Any] = {"best_fixed": best, "success": table, "against_best_fixed": paired,
                           "disjoint_above_best_fixed": {name: disjoint(table[name], table[best])
                                                         for name in gates if name != ORACLE}}
    if ORACLE in paired:  # on the oracle's maps: its headroom, and what the learned gate gains there
        headroom = paired[ORACLE]["difference"]
        maps = paired[ORACLE]["maps"]
        gained = _paired(per_seed, RIL, best, maps)["difference"] if RIL in paired else None
        out["headroom"] = paired[ORACLE]
        out["gained_on_oracle_maps"] = gained
        # a share of a headroom whose interval reaches 0 is noise over noise (it read 200% on blind-demos)
        significant = headroom is not None and paired[ORACLE]["ci_low"] is not None and paired[ORACLE]["ci_low"] > 0
        out["closed_share"] = gained / headroom if significant and gained is not None else None
    analyses = [row["gate_analysis"] for row in per_seed if "gate_analysis" in row]
    if analyses:
        out["analysis"] = {key: summarise([a.get(key) for a in analyses]) for key in
                           ("mean_weight", "disagreement_share", "follows_rl_share", "follows_il_share",
                            "crowding_slope", "confidence_slope")}
        out["analysis"]["crowding_intervals"] = [a.get("crowding_interval") for a in analyses]
    return out


def lines(gate: dict) -> list[str]:
    """The gate table's findings in sentences, for compare.md."""
    best = gate["best_fixed"]
    parts = []
    for name, difference in gate["against_best_fixed"].items():
        disjoint_ = gate["disjoint_above_best_fixed"].get(name)
        above = "" if disjoint_ is None else \
            f"; seed intervals {'disjoint above' if disjoint_ else 'not disjoint above'}"
        parts.append(f"{name} {_signed(difference['difference'])} [{_signed(difference['ci_low'])}, "
                     f"{_signed(difference['ci_high'])}] ({difference['verdict']}{above})")
    out = [f"Gates against the best fixed policy between RIL's parts ({best}, by mean test success), success "
           f"paired on the shared maps: {'; '.join(parts)}."]
    if "headroom" in gate:
        headroom = gate["headroom"]["difference"]
        if headroom is not None and headroom < 0.01:
            out.append(f"The oracle's headroom is {headroom:+.3f}: under 1 point, so no gate between these two "
                       "policies can matter here.")
        elif gate.get("closed_share") is None:
            low, high = gate["headroom"]["ci_low"], gate["headroom"]["ci_high"]
            out.append(f"The oracle's headroom is {headroom:+.3f} [{_signed(low)}, {_signed(high)}] on its "
                       f"{gate['headroom']['maps']} maps: not distinguishable from 0, so no share of it is given.")
        else:
            out.append(f"The oracle's headroom is {headroom:+.3f} on its {gate['headroom']['maps']} maps; the learned "
                       f"gate gains {gate['gained_on_oracle_maps']:+.3f} there, {gate['closed_share']:.0%} of it.")
    analysis = gate.get("analysis")
    if analysis:
        slope = analysis["crowding_slope"]
        share = analysis["follows_rl_share"]["mean"]
        follows = f", where the policy takes RL's action {share:.0%} of the time" if share is not None else ""
        if slope["mean"] is None:
            trend = "No moving agents came near, so w's trend with crowding is not measured"
        elif slope["mean"] == 0 and slope["ci_low"] == slope["ci_high"] == 0:
            trend = "The kept gate's w is constant (the untrained w = 0.5 was kept)"
        else:
            trend = (f"The learned gate's w changes by {slope['mean']:+.3f} [{_signed(slope['ci_low'])}, "
                     f"{_signed(slope['ci_high'])}] per nearby moving agent (mean of the seeds' slopes)")
        out.append(f"{trend}. RL and IL disagree on {analysis['disagreement_share']['mean']:.0%} of visited "
                   f"states{follows}.")
    return out


def _paired(per_seed: list[dict], subject: str, other: str, maps: int | None = None) -> dict:
    """Subject minus other in success, paired on the first maps both played (the oracle plays only the first
    `ORACLE_MAPS`), or on the first `maps`."""
    played = min(len(row["outcomes"][name]["steps"]) for row in per_seed for name in (subject, other))
    maps = played if maps is None else min(maps, played)
    subject_records = [_first(row["outcomes"][subject], maps) for row in per_seed]
    other_records = [_first(row["outcomes"][other], maps) for row in per_seed]
    return compare_pair(subject, other, subject_records, other_records).differences["success_rate"].to_dict()


def _first(record: dict, maps: int) -> dict:
    """A per-map outcome record (`EpisodeOutcomes.to_dict`) cut to its first `maps` maps."""
    return {key: value[:maps] for key, value in record.items()}


def _signed(value: float | None) -> str:
    return "n/a" if value is None else f"{value:+.3f}"
