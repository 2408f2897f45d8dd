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
from rilnav.agents.registry import RIL, Role, integrations_with_parts, with_role
from rilnav.evaluate import run_episodes
from rilnav.experiments.gate_analysis import analyse_gate
from rilnav.experiments.oracle import even_mixture, oracle_outcomes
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
BASE_MAPS = 200
"""Model-selection validation maps on which the oracle's base, the best fixed policy, is chosen (never test maps)."""


def seed_extras(ril: Any, world: World, maps: np.ndarray, study: bool, seed: int) -> tuple[dict, dict]:
    """(with `study`: the test outcomes of the oracle, keyed `ORACLE`, and of a gate fitted by the other method
    on the same parts, keyed `OTHER_METHOD`; details for the seed's row: the gate analysis, and with `study` the
    oracle's log and the other fit's log)."""
    details: dict[str, Any] = {"gate_analysis": analyse_gate(ril, world, maps[:ANALYSIS_MAPS]).to_dict()}
    episodes = {}
    if study:
        base = oracle_base(ril.rl, ril.il, ril.temperature, world, seed)
        episodes[ORACLE], log = oracle_outcomes(ril.rl, ril.il, world, maps[:ORACLE_MAPS], ril.temperature, base=base)
        details["oracle"] = log.to_dict()
        other, details["other_method"] = refit(ril, world, seed)
        episodes[OTHER_METHOD] = run_episodes(other, world, maps)
    return episodes, details


def oracle_base(rl: Any, il: Any, temperature: float, world: World, seed: int) -> tuple[str, Any]:
    """The fixed policy the oracle improves on: whichever of RL alone, IL alone and w = 0.5 succeeds most on the
    seed's first `BASE_MAPS` model-selection maps (w = 0.5 on a tie), as (its part name, the policy). Where RL alone
    is far above the even mixture, an oracle over the mixture falls below RL alone, and below the gates."""
    maps = SELECTION.maps(world, seed, BASE_MAPS)
    candidates = {"fixed_0.5": even_mixture(rl, il, temperature), "rl_part": rl, "il_part": il}
    success = {name: run_episodes(policy, world, maps).success.mean() for name, policy in candidates.items()}
    best = max(candidates, key=lambda name: success[name])  # (the first of the best: w = 0.5 on a tie)
    return best, candidates[best]


def part_key(name: str, what: str) -> str:
    """The ablation key of `what` ("rl_part", "il_part", "fixed_0.5" or "oracle", labelled by
    `compare_report.PART_ENDINGS`) for the integration `name` ("ril_oracle" for RIL)."""
    return f"{name}_{what}"


def parts_extras(policy: Any, name: str, world: World, maps: np.ndarray, study: bool, seed: int
                 ) -> tuple[dict, dict]:
    """An integration with parts of its own (`registry.integrations_with_parts`) on the test maps: its parts alone
    and at w = 0.5 (softmax at its `temperature`), and with `study` the oracle between its parts on the first
    `ORACLE_MAPS`, over the best of those three on validation maps (`oracle_base`), so the headroom of each pair
    of parts is known; the details for the seed's row (the oracle's log)."""
    even = even_mixture(policy.rl, policy.il, policy.temperature)
    episodes = {part_key(name, what): run_episodes(part, world, maps)
                for what, part in (("rl_part", policy.rl), ("il_part", policy.il), ("fixed_0.5", even))}
    details = {}
    if study:
        base = oracle_base(policy.rl, policy.il, policy.temperature, world, seed)
        episodes[part_key(name, "oracle")], log = oracle_outcomes(policy.rl, policy.il, world, maps[:ORACLE_MAPS],
                                                                   policy.temperature, base=base)
        details[part_key(name, "oracle")] = log.to_dict()
    return episodes, details


def parts_summary(per_seed: list[dict], results: dict, ablations: dict, name: str) -> dict:
    """The gate table of one integration with parts of its own: its success against the best fixed policy between
    its own parts, and the oracle's headroom between them and the share of it it closes (as `summary` does for
    RIL)."""
    fixed = tuple(part_key(name, what) for what in ("rl_part", "il_part", "fixed_0.5"))
    best = max(fixed, key=lambda key: (ablations[key]["success_rate"]["mean"], -fixed.index(key)))
    oracle = part_key(name, "oracle")
    table = {key: ablations[key]["success_rate"] for key in (*fixed, oracle) if key in ablations}
    table[name] = results[name]["success_rate"]
    gates = [key for key in (name, oracle) if key in table]
    paired = {key: _paired(per_seed, key, best) for key in gates}
    out: dict[str, Any] = {"best_fixed": best, "success": table, "against_best_fixed": paired,
                           "disjoint_above_best_fixed": {name: disjoint(table[name], table[best])}}
    if oracle in paired:
        out |= _headroom(per_seed, paired[oracle], name, best)
    return out


def _headroom(per_seed: list[dict], oracle: dict, gated: str, best: str) -> dict:
    """On the oracle's maps: its headroom over `best`, what `gated` gains there, and the share of the headroom
    that is (None where the headroom's interval reaches 0: a share of noise over noise read 200% on blind-demos)."""
    headroom, maps = oracle["difference"], oracle["maps"]
    gained = _paired(per_seed, gated, best, maps)["difference"]
    significant = headroom is not None and oracle["ci_low"] is not None and oracle["ci_low"] > 0
    return {"headroom": oracle, "gained_on_oracle_maps": gained,
            "closed_share": gained / headroom if significant and gained is not None else None}


def refit(ril: Any, world: World, seed: int) -> tuple[Any, dict]:
    """RIL's parts with a fresh gate fitted by the method RIL did not use (CEM for counterfactual and back), on
    the same maps with the same sizes: the two methods compared on one pair of policies."""
    config = GateConfig(**ril.algo_config["gate"])
    other = "cem" if config.method == "counterfactual" else "counterfactual"
    config = replace(config, method=other, hidden=())  # (CEM searches the linear gate)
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
    integrations = [name for name in with_role(Role.INTEGRATION) if name not in integrations_with_parts()]
    table |= {name: results[name]["success_rate"] for name in (RIL, *integrations) if name in results}
    gates = [name for name in (RIL, OTHER_METHOD, *integrations, ORACLE) if name in table]
    paired = {name: _paired(per_seed, name, best) for name in gates}
    out: dict[str, Any] = {"best_fixed": best, "success": table, "against_best_fixed": paired,
                           "disjoint_above_best_fixed": {name: disjoint(table[name], table[best])
                                                         for name in gates if name != ORACLE}}
    if ORACLE in paired and RIL in paired:  # on the oracle's maps: its headroom, and what the learned gate gains
        out |= _headroom(per_seed, paired[ORACLE], RIL, best)
        # every gate's gain there and share of the headroom (the best integration is judged by it, not only RIL)
        shares = {name: _headroom(per_seed, paired[ORACLE], name, best) for name in gates if name != ORACLE}
        out["by_gate_on_oracle_maps"] = {name: {"gained": found["gained_on_oracle_maps"],
                                                "closed_share": found["closed_share"]}
                                         for name, found in shares.items()}
    elif ORACLE in paired:
        out |= {"headroom": paired[ORACLE], "gained_on_oracle_maps": None, "closed_share": None}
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
        out.append(_headroom_line(gate))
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


def parts_lines(name: str, label: str, gate: dict) -> list[str]:
    """`parts_summary`'s findings in sentences, for compare.md."""
    difference = gate["against_best_fixed"][name]
    out = [f"{label} against the best fixed policy between its own parts ({gate['best_fixed']}), success paired on "
           f"the shared maps: {_signed(difference['difference'])} [{_signed(difference['ci_low'])}, "
           f"{_signed(difference['ci_high'])}] ({difference['verdict']})."]
    if "headroom" in gate:
        line = _headroom_line(gate)
        out.append(f"Between {label}'s parts, t{line[1:]}")
    return out


def _headroom_line(gate: dict) -> str:
    """The oracle's headroom over the best fixed policy, and the share of it the learned gate (or switch) closes."""
    headroom, maps = gate["headroom"]["difference"], gate["headroom"]["maps"]
    if headroom is not None and headroom < 0.01:
        return (f"The oracle's headroom is {headroom:+.3f}: under 1 point, so no gate between these two policies can "
                "matter here.")
    if gate.get("closed_share") is None:
        low, high = gate["headroom"]["ci_low"], gate["headroom"]["ci_high"]
        return (f"The oracle's headroom is {_signed(headroom)} [{_signed(low)}, {_signed(high)}] on its {maps} maps: "
                "not distinguishable from 0, so no share of it is given.")
    return (f"The oracle's headroom is {headroom:+.3f} on its {maps} maps; the learned integration gains "
            f"{gate['gained_on_oracle_maps']:+.3f} there, {gate['closed_share']:.0%} of it.")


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
