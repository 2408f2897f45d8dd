"""The expert planner: detours and waits around moving agents, safety, batching, quality on random maps."""

import numpy as np
import pytest

from rilnav import GridNavConfig
from rilnav.env import core
from rilnav.evaluate import evaluate, run_episodes
from rilnav.expert import ExpertPolicy, ShortestPathPolicy
from rilnav.expert.collect import collect_demonstrations
from rilnav.worlds import as_world

# The short way along the top row is the moving agent's only corridor; the safe way is the long detour.
DETOUR = "A..o..G\n.XXXXX.\n......."
# A moving agent stands in the gap of a wall: the expert must wait beside it, or go round it.
GATE = "...X...\nA..o..G\n...X..."
# A moving agent in front of the agent in open ground: sidestep or wait, then pass.
SIDESTEP = "......\nA.o..G\n......"


@pytest.mark.parametrize("layout", [DETOUR, GATE, SIDESTEP], ids=["detour", "gate", "sidestep"])
def test_the_expert_reaches_the_goal_where_the_plain_shortest_path_collides(layout):
    config = GridNavConfig(layout=layout)
    seeds = np.arange(100, dtype=np.uint64)
    expert = run_episodes(ExpertPolicy(config), as_world(config), seeds).summary()
    plain = run_episodes(ShortestPathPolicy(config), as_world(config), seeds).summary()
    assert expert.success_rate >= 0.97 and expert.collision_rate <= 0.03
    assert plain.success_rate <= 0.5  # these maps really need the moving agents avoided


def test_the_detour_is_taken_from_the_first_step():
    config = GridNavConfig(layout=DETOUR)
    state = core.reset(config, [0])
    assert ExpertPolicy(config).act_state(state).tolist() == [1]  # down, into the long way round
    assert ShortestPathPolicy(config).act_state(state).tolist() == [3]  # right, towards the moving agent


def test_with_a_moving_agent_ahead_the_expert_waits_by_bumping_the_wall():
    config = GridNavConfig(layout=SIDESTEP)
    state = core.reset(config, [0])
    # Right is risky (the moving agent may step left); up and down lead nowhere safe either, so it waits.
    assert ExpertPolicy(config).act_state(state).tolist() == [2]


def test_the_goal_is_always_safe_to_enter():
    # Moving agents never enter the goal, so stepping onto it is taken even beside one.
    config = GridNavConfig(layout="A.Go\n....")
    state = core.reset(config, [0])
    state, *_ = core.step(state, np.array([3]))
    assert ExpertPolicy(config).act_state(state).tolist() == [3]


@pytest.mark.parametrize("fields", [{}, {"wall_is_obstacle": True}, {"n_obstacles": 30, "n_agents": 0}])
def test_it_never_walks_into_an_obstacle_or_a_counted_wall(fields):
    config = GridNavConfig(**fields)
    state = core.reset(config, np.arange(300))
    expert = ExpertPolicy(config)
    for _ in range(60):
        result = core.step_inplace(state, expert.act_state(state), None)
        assert not np.isin(result.collision_cause, [core.CAUSE_OBSTACLE, core.CAUSE_WALL]).any()
        done = result.terminated | result.truncated
        state.episode[done] += 1
        core.reset_inplace(state, done)


def test_batch_decisions_equal_one_env_at_a_time():
    config = GridNavConfig()
    state = core.reset(config, np.arange(16))
    rng = np.random.default_rng(0)
    for _ in range(20):
        state, *_ = core.step(state, rng.integers(0, 4, size=16), None)
        batched = ExpertPolicy(config).act_state(state)
        single = [ExpertPolicy(config).act_state(state.select(i))[0] for i in range(16)]
        assert batched.tolist() == single


def test_it_is_deterministic_and_its_cache_follows_new_maps():
    config = GridNavConfig()
    expert = ExpertPolicy(config)
    first = core.reset(config, np.arange(32))
    second = core.reset(config, np.arange(32), episodes=np.ones(32, dtype=np.int64))
    a, b = expert.act_state(first), expert.act_state(second)
    assert np.array_equal(a, ExpertPolicy(config).act_state(first))
    assert np.array_equal(b, ExpertPolicy(config).act_state(second))


def test_acting_from_grid_observations_equals_acting_from_the_state():
    config = GridNavConfig()
    state = core.reset(config, np.arange(64))
    expert = ExpertPolicy(config)
    assert np.array_equal(expert.act(core.observe(state)), expert.act_state(state))


def test_egocentric_observations_are_refused():
    config = GridNavConfig(obs_mode="egocentric")
    state = core.reset(config, [0])
    with pytest.raises(ValueError, match="grid"):
        ExpertPolicy(config).act(core.observe(state))


def test_success_on_200_default_maps():
    config = GridNavConfig()
    result = evaluate(ExpertPolicy(config), config, n_maps=200)
    assert result.success_rate >= 0.97 and result.collision_rate <= 0.03
    plain = evaluate(ShortestPathPolicy(config), config, n_maps=200)
    assert plain.success_rate < result.success_rate


def test_collection_gives_up_when_the_demonstrator_can_never_succeed():
    from rilnav.expert.collect import HOPELESS_ATTEMPTS

    world = GridNavConfig(height=3, width=3, n_obstacles=0, n_agents=0, max_steps=1, min_goal_distance=2)
    with pytest.raises(ValueError, match=f"reached the goal in none of {HOPELESS_ATTEMPTS + 240} attempts"):
        collect_demonstrations(world, 3)
    kept = collect_demonstrations(world, 3, include_failures=True)  # failures kept: nothing to give up on
    assert kept.n_episodes == 3 and not kept.episode_success.any()
    with pytest.raises(ValueError, match="more than the 16777216 training maps"):
        collect_demonstrations(world, 2**24 + 1)
