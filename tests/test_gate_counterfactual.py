"""Counterfactual gate training and the oracle gate: paired rollouts from saved states (common random numbers),
labels and a fitted gate that pick the right side where one side is known to be right, determinism per seed.
The known regions: scripted RL steps around an obstacle that blocks the goal-ward move (where scripted IL, blind
to obstacles, collides) and walks away from the goal elsewhere (where IL is right)."""

import numpy as np
import pytest
import torch

from rilnav import GridNavConfig
from rilnav.agents.integration.branching import action_returns, return_difference
from rilnav.agents.integration.gate import Gate, IntegratedPolicy
from rilnav.agents.integration.gate_config import GateConfig
from rilnav.agents.integration.gate_counterfactual import disagreements, label_states
from rilnav.agents.integration.gate_fit import train_gate
from rilnav.agents.integration.gate_selection import reused
from rilnav.evaluate import run_episodes
from rilnav.experiments.oracle import OracleConfig, oracle_outcomes
from rilnav.seeds import validation_seeds
from rilnav.worlds import as_world

torch.set_num_threads(1)
WORLD = GridNavConfig(height=8, width=8, n_obstacles=12, n_agents=3, obs_mode="egocentric", max_steps=30)
VIEW = WORLD.view_size
PLANE = VIEW * VIEW
CENTRE = VIEW // 2
STEP = ((-1, 0), (1, 0), (0, -1), (0, 1))  # up, down, left, right


def _cells(obs: np.ndarray, plane: int) -> np.ndarray:
    return obs[:, plane * PLANE:(plane + 1) * PLANE].reshape(len(obs), VIEW, VIEW) > 0


def towards_goal(obs: np.ndarray) -> np.ndarray:
    d_row, d_col = obs[:, 3 * PLANE], obs[:, 3 * PLANE + 1]
    vertical = np.where(d_row < 0, 0, 1)
    horizontal = np.where(d_col < 0, 2, 3)
    return np.where(np.abs(d_row) >= np.abs(d_col), vertical, horizontal)


def _free(obs: np.ndarray, action: np.ndarray) -> np.ndarray:
    target = np.array(STEP)[action] + CENTRE
    return ~_cells(obs, 0)[np.arange(len(obs)), target[:, 0], target[:, 1]]


def blocked(obs: np.ndarray) -> np.ndarray:
    """An obstacle on the cell the goal-ward move enters: the region where walking blind is fatal."""
    return ~_free(obs, towards_goal(obs))


def sidestep(obs: np.ndarray) -> np.ndarray:
    """The first free move, trying the goal-ward move first (the move that does not hit an obstacle)."""
    chosen = towards_goal(obs)
    for action in (3, 2, 1, 0):
        free = _free(obs, np.full(len(obs), action))
        chosen = np.where(~_free(obs, chosen) & free, action, chosen)
    return chosen


class Scripted:
    """A fake policy from a rule on observations: scores peaked on its action (`scale`), features
    [blocked, not]."""

    def __init__(self, rule, scale: float) -> None:
        self.rule, self.scale = rule, scale

    def scores(self, obs: np.ndarray) -> torch.Tensor:
        return self.scale * torch.nn.functional.one_hot(torch.as_tensor(self.rule(obs)), 4).float()

    def features(self, obs: np.ndarray) -> torch.Tensor:
        near = torch.as_tensor(blocked(obs), dtype=torch.float32)[:, None]
        return torch.cat([near, 1 - near], dim=1)

    def act(self, obs: np.ndarray) -> np.ndarray:
        return self.rule(obs)


def rl_rule(obs: np.ndarray) -> np.ndarray:
    """Right where an obstacle blocks the goal-ward move (it steps around), wrong elsewhere (it walks away)."""
    away = np.array([1, 0, 3, 2])[towards_goal(obs)]
    return np.where(blocked(obs), sidestep(obs), away)


def integrated() -> IntegratedPolicy:
    # IL's logits are peaked and RL's Q-values flat, so the even mixture follows IL where they disagree.
    return IntegratedPolicy(Scripted(rl_rule, 0.01), Scripted(towards_goal, 5.0), Gate(4), temperature=0.05)


def test_identical_actions_get_identical_returns_and_rollouts_differ():
    world = as_world(WORLD)
    batch = world.episodes(validation_seeds(20))
    saved = world.save_envs(batch, np.arange(20))
    returns = action_returns(world, saved, np.zeros(20, dtype=np.int64), np.tile([[1, 1]], (20, 1)),
                             towards_goal, rollouts=6)
    assert returns.shape == (20, 2, 6)
    assert np.array_equal(returns[:, 0], returns[:, 1])  # common random numbers
    assert len({tuple(row) for row in returns[:, 0]}) > 1 and (returns[:, 0].std(axis=1) > 0).any()
    mean, error = return_difference(returns)
    assert np.array_equal(mean, np.zeros(20)) and np.array_equal(error, np.zeros(20))


def test_more_rollouts_extend_the_same_draws():
    world = as_world(WORLD)
    batch = world.episodes(validation_seeds(8))
    saved = world.save_envs(batch, np.arange(8))
    steps, pairs = np.zeros(8, dtype=np.int64), np.tile([[0, 3]], (8, 1))
    all_six = action_returns(world, saved, steps, pairs, towards_goal, rollouts=6)
    first, rest = (action_returns(world, saved, steps, pairs, towards_goal, rollouts=3, first_rollout=k)
                   for k in (0, 3))
    assert np.array_equal(all_six, np.concatenate([first, rest], axis=2))


def test_labels_say_rl_where_it_is_right_and_il_elsewhere():
    world, policy = as_world(WORLD), integrated()
    seeds = validation_seeds(120)
    _, found = disagreements(policy, world, seeds)
    labels = label_states(policy, world, seeds, set(found), rollouts=8)
    near = labels.features[:, 0].numpy() > 0
    decisive = labels.weight > 0
    assert (near & decisive).sum() > 30 and (~near & decisive).sum() > 30
    # weighted by how much the choice is worth, the labels pick RL where it is right and IL elsewhere
    assert np.average(labels.rl_better[near & decisive], weights=labels.weight[near & decisive]) > 0.7
    assert np.average(~labels.rl_better[~near & decisive], weights=labels.weight[~near & decisive]) > 0.7


def _fit(seed: int) -> tuple[IntegratedPolicy, object]:
    policy = integrated()
    config = GateConfig(rounds=2, states=400, rollouts=6, train_maps=120, selection_maps=120)
    log = train_gate(policy, as_world(WORLD), validation_seeds(120), validation_seeds(120, 10_000), config, seed=seed)
    return policy, log


@pytest.fixture(scope="module")
def fitted():
    return _fit(0)


def test_the_fitted_gate_takes_rl_where_it_is_right_and_il_elsewhere(fitted):
    policy, log = fitted
    assert log.method == "counterfactual" and log.kept == "fitted" and len(log.rounds) == 2
    # in this world the two actions' returns differ by far more than their noise at most labelled states
    assert all(0.5 * r["decisive"] < r["significant"] <= r["decisive"] for r in log.rounds)
    core_state = as_world(WORLD).episodes(validation_seeds(300, 30_000))
    obs = core_state.observations()
    right = blocked(obs)
    taken = policy.act(obs)
    assert right.sum() > 20 and (~right).sum() > 20
    assert (taken[right] == rl_rule(obs)[right]).mean() > 0.9
    assert (taken[~right] == towards_goal(obs)[~right]).mean() > 0.9
    # and the gated policy beats both of its parts and the even mixture on the selection maps' return
    returns = {name: ref["average_reward"] for name, ref in log.references.items()}
    assert returns["gate"] > max(returns["rl"], returns["il"], returns["fixed_0.5"])


def test_the_fit_is_deterministic_per_seed(fitted):
    policy, log = fitted
    again, again_log = _fit(0)
    assert torch.equal(policy.gate.linear.weight, again.gate.linear.weight)
    assert log.rounds[-1]["decided_right"] == again_log.rounds[-1]["decided_right"]


def test_references_taken_from_the_selection_are_those_a_replay_gives(fitted):
    # the kept gate and the untrained (zero) gate were played on the selection maps; the references reuse them
    policy, log = fitted
    assert log.references["gate"]["average_reward"] == log.selection_return["fitted"]
    assert log.references["fixed_0.5"]["average_reward"] == log.selection_return["untrained"]
    for name, weight in (("fixed_0.5", 0.5), ("gate", None)):
        variant = IntegratedPolicy(policy.rl, policy.il, policy.gate, policy.temperature, fixed_weight=weight)
        replay = run_episodes(variant, as_world(WORLD), validation_seeds(120, 10_000)).summary().to_dict()
        assert {k: v for k, v in replay.items() if "seconds" not in k} == \
            {k: v for k, v in log.references[name].items() if "seconds" not in k}


def test_an_untrained_gate_that_is_not_zero_is_not_taken_for_the_even_mixture():
    kept, untrained = object(), object()
    zero = Gate(4).state_dict()
    assert reused(kept, untrained, zero) == {"gate": kept, "fixed_0.5": untrained}
    moved = {**zero, "linear.bias": torch.tensor([0.3])}
    assert reused(kept, untrained, moved) == {"gate": kept}


def test_the_oracle_uses_both_sides_and_beats_the_even_mixture():
    world, policy = as_world(WORLD), integrated()
    seeds = validation_seeds(60, 20_000)
    outcomes, log = oracle_outcomes(policy.rl, policy.il, world, seeds, policy.temperature,
                                    OracleConfig(rollouts=8, max_rollouts=16))
    even = IntegratedPolicy(policy.rl, policy.il, policy.gate, policy.temperature, fixed_weight=0.5)
    from rilnav.evaluate import run_episodes

    assert outcomes.summary().average_reward > run_episodes(even, world, seeds).summary().average_reward
    assert log.disagreements > 0 and log.decided_rl > 0 and log.decided_il > 0
    assert log.episodes_played >= 2 * 8 * (log.decided_rl + log.decided_il)


def test_a_world_that_cannot_branch_is_refused_in_one_line():
    from rilnav.worlds.base import World, WorldError

    class Plain(World):
        observation_space = action_space = max_steps = None

        def episodes(self, seeds):
            raise AssertionError

        def vector_env(self, num_envs):
            raise AssertionError

        def to_dict(self):
            return {}

    with pytest.raises(WorldError, match="cannot continue a saved episode"):
        Plain().branch([], np.zeros(0))


def test_a_gymnasium_world_branches_with_common_random_numbers():
    import minigrid  # noqa: F401  (registers the envs)

    world = as_world("MiniGrid-Dynamic-Obstacles-6x6-v0")
    batch = world.episodes(validation_seeds(6))
    for _ in range(2):
        batch.step(np.full(6, 2), np.ones(6, dtype=np.bool_))  # forward, twice
    saved = world.save_envs(batch, np.arange(6))
    returns = action_returns(world, saved, np.full(6, 2), np.tile([[1, 1]], (6, 1)), lambda obs: np.full(len(obs), 2),
                             rollouts=3)
    assert np.array_equal(returns[:, 0], returns[:, 1])
    # the saved envs are copies: playing the branches left the batch where it was
    assert np.array_equal(world.branch(saved, np.zeros(6)).observations(), batch.observations())


def _record(success: str) -> dict:
    n = len(success)
    return {"success": success, "collided": "0" * n, "truncated": "0" * n, "returns": [float(c) for c in success],
            "steps": [5] * n}


def _summary(values: list[float]) -> dict:
    from rilnav.experiments.stats import summarise

    return {"success_rate": summarise(values, (0.0, 1.0))}


def test_the_gate_table_measures_headroom_on_the_oracles_maps():
    from rilnav.experiments import gate_study

    # 3 seeds, 100 test maps; the oracle played the first 40 of them
    rows = [{"outcomes": {"ril_rl_part": _record("0000000000" * 10), "ril_il_part": _record("1100110011" * 10),
                          "ril_fixed_0.5": _record("1000110011" * 10), "ril": _record("1110110011" * 10),
                          "ril_oracle": _record("1111" * 10)},
             "gate_analysis": {"mean_weight": 0.6, "disagreement_share": 0.3, "follows_rl_share": 0.5,
                               "follows_il_share": 0.5, "crowding_slope": 0.02 + 0.01 * seed,
                               "confidence_slope": -0.1, "crowding_interval": [0.01, 0.05]}}
            for seed in range(3)]
    ablations = {name: _summary([rows[0]["outcomes"][name]["success"].count("1") / 100] * 3)
                 for name in gate_study.FIXED}
    ablations[gate_study.ORACLE] = _summary([1.0] * 3)
    results = {"ril": _summary([0.7] * 3)}
    gate = gate_study.summary(rows, results, ablations)
    assert gate["best_fixed"] == "ril_il_part"
    assert gate["headroom"]["difference"] == pytest.approx(0.4) and gate["headroom"]["maps"] == 40
    assert gate["headroom"]["ci_low"] > 0
    assert gate["gained_on_oracle_maps"] == pytest.approx(0.1) and gate["closed_share"] == pytest.approx(0.25)
    assert gate["against_best_fixed"]["ril"]["difference"] == pytest.approx(0.1)
    assert gate["analysis"]["crowding_slope"]["mean"] == pytest.approx(0.03)
    text = " ".join(gate_study.lines(gate))
    assert "headroom is +0.400 on its 40 maps" in text and "25% of it" in text


def test_a_headroom_under_one_point_says_no_gate_can_matter():
    from rilnav.experiments import gate_study

    rows = [{"outcomes": {"ril_rl_part": _record("1110"), "ril_il_part": _record("1110"),
                          "ril_fixed_0.5": _record("1110"), "ril": _record("1110"), "ril_oracle": _record("1110")}}
            for _ in range(2)]
    ablations = {name: _summary([0.75, 0.75]) for name in (*gate_study.FIXED, gate_study.ORACLE)}
    gate = gate_study.summary(rows, {"ril": _summary([0.75, 0.75])}, ablations)
    assert gate["headroom"]["difference"] == 0 and not gate["disjoint_above_best_fixed"]["ril"]
    assert "no gate between these two policies can matter here" in " ".join(gate_study.lines(gate))


def test_a_headroom_within_the_noise_gets_no_closed_share():
    from rilnav.experiments import gate_study

    # the oracle wins one map and loses another against the best fixed policy: +1.5 points, interval across 0
    rows = [{"outcomes": {"ril_rl_part": _record("1" * 60 + "0" * 4), "ril_il_part": _record("0" * 64),
                          "ril_fixed_0.5": _record("0" * 64), "ril": _record("1" * 60 + "0" * 4),
                          "ril_oracle": _record("0" + "1" * 59 + "1100")}} for _ in range(2)]
    ablations = {name: _summary([0.9, 0.9]) for name in (*gate_study.FIXED, gate_study.ORACLE)}
    ablations["ril_rl_part"] = _summary([0.95, 0.95])
    gate = gate_study.summary(rows, {"ril": _summary([0.95, 0.95])}, ablations)
    assert gate["best_fixed"] == "ril_rl_part"
    assert gate["headroom"]["difference"] > 0.01 and gate["headroom"]["ci_low"] <= 0
    assert gate["closed_share"] is None
    text = " ".join(gate_study.lines(gate))
    assert "not distinguishable from 0" in text and "of it." not in text


def test_the_oracle_improves_on_the_best_fixed_policy_not_on_a_weaker_mixture():
    """Where RL alone is far above the even mixture (IL's peaked logits pull the mixture to IL's bad rule), the
    gate study's oracle improves on RL alone, chosen on validation maps; over the mixture it would land below."""
    from rilnav.experiments.gate_study import oracle_base

    def away(obs: np.ndarray) -> np.ndarray:
        return np.array([1, 0, 3, 2])[towards_goal(obs)]

    world, rl, il = as_world(WORLD), Scripted(sidestep, 0.01), Scripted(away, 5.0)
    name, base = oracle_base(rl, il, 0.05, world, seed=0)
    assert (name, base) == ("rl_part", rl)
    seeds, config = validation_seeds(40, 30_000), OracleConfig(rollouts=4, max_rollouts=8)
    over_best, log = oracle_outcomes(rl, il, world, seeds, 0.05, config, base=(name, base))
    over_even, even_log = oracle_outcomes(rl, il, world, seeds, 0.05, config)
    assert (log.base, even_log.base) == ("rl_part", "fixed_0.5")
    rl_alone = run_episodes(rl, world, seeds).success.mean()
    assert over_best.success.mean() >= rl_alone > over_even.success.mean()
