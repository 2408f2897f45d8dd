"""The batched Numba core against an independent pure-Python reading of the step rules in docs/environment.md.

`oracle_step` below is written from docs/environment.md ("One step"), not from `core.py`: one step of
one environment on plain Python tuples. The only thing it shares with the implementation is where the
moving agents' random directions come from: `draw_below(seed, STREAM_MOVERS, episode, step_index,
mover_index, 4)` (counter-based randomness, so the direction is part of the contract, not of the rules).

Rules (docs/environment.md, made precise where it is terse):
  * the agent moves first; off the grid it stays (a "wall" collision only with `wall_is_obstacle`); into
    an obstacle it collides and stays on its previous cell;
  * then every moving agent, in index order, takes a direction and stays if the target is off the grid,
    an obstacle, the goal, or the *current* cell of another mover (earlier movers have already moved);
  * the agent collides with a mover when they share a cell after the moves or swapped cells;
  * a collision puts the agent back on its previous cell; reaching the goal is success;
  * reward = reward_step + reward_goal * success + reward_collision * collision;
    terminated = success or (collision and collision_ends_episode); truncated = not terminated and the
    step count reached max_steps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from rilnav.env import core
from rilnav.env.config import GridNavConfig
from rilnav.env.counter_rng import STREAM_MOVERS, draw_below

UP, DOWN, LEFT, RIGHT = 0, 1, 2, 3
MOVES = {UP: (-1, 0), DOWN: (1, 0), LEFT: (0, -1), RIGHT: (0, 1)}
NONE, OBSTACLE, AGENT, WALL = 0, 1, 2, 3


def test_collision_cause_codes_are_the_documented_ones():
    assert core.COLLISION_CAUSES == ("none", "obstacle", "agent", "wall")
    assert core.COLLISION_CAUSES.index("obstacle") == OBSTACLE
    assert core.COLLISION_CAUSES.index("agent") == AGENT
    assert core.COLLISION_CAUSES.index("wall") == WALL


# ---------------------------------------------------------------------------------------------------
# The oracle
# ---------------------------------------------------------------------------------------------------


@dataclass
class Outcome:
    agent: tuple[int, int]
    movers: list[tuple[int, int]]
    reward: float
    terminated: bool
    truncated: bool
    success: bool
    collision: bool
    cause: int


def mover_direction(seed: int, episode: int, step_index: int, mover: int) -> int:
    return int(draw_below(np.uint64(seed), STREAM_MOVERS, int(episode), int(step_index), int(mover), 4))


def oracle_step(cfg: GridNavConfig, obstacles: set, goal: tuple, agent: tuple, movers: list,
                seed: int, episode: int, steps_before: int, action: int) -> Outcome:
    """One step of one environment, from the rules of docs/environment.md."""
    height, width = cfg.height, cfg.width

    def on_grid(cell):
        return 0 <= cell[0] < height and 0 <= cell[1] < width

    def shifted(cell, direction):
        dr, dc = MOVES[direction]
        return (cell[0] + dr, cell[1] + dc)

    # 1. The agent moves.
    previous = tuple(agent)
    target = shifted(previous, action)
    cause = NONE
    if not on_grid(target):
        position = previous
        if cfg.wall_is_obstacle:
            cause = WALL
    elif target in obstacles:
        position = previous
        cause = OBSTACLE
    else:
        position = target

    # 2. The movers move, in index order, each seeing the others' current cells.
    before = [tuple(m) for m in movers]
    now = list(before)
    for index in range(len(now)):
        wanted = shifted(now[index], mover_direction(seed, episode, steps_before, index))
        blocked = (
            not on_grid(wanted)
            or wanted in obstacles
            or wanted == tuple(goal)
            or any(wanted == now[j] for j in range(len(now)) if j != index)
        )
        if not blocked:
            now[index] = wanted

    # 3. Collisions with movers: sharing a cell after the moves, or swapping cells.
    if cause == NONE:
        shares = any(cell == position for cell in now)
        swaps = position != previous and any(
            b == position and a == previous for b, a in zip(before, now)
        )
        if shares or swaps:
            cause = AGENT

    collision = cause != NONE
    if collision:
        position = previous
    success = (not collision) and position == tuple(goal)
    steps_after = steps_before + 1
    reward = cfg.reward_step + (cfg.reward_goal if success else 0.0) + (cfg.reward_collision if collision else 0.0)
    terminated = success or (collision and cfg.collision_ends_episode)
    truncated = (not terminated) and steps_after >= cfg.max_steps
    return Outcome(position, now, reward, terminated, truncated, success, collision, cause)


def env_view(state: core.EnvState, i: int):
    """Env i of a batch as plain Python values: obstacles set, goal, agent, movers."""
    obstacles = {(int(r), int(c)) for r, c in zip(*np.nonzero(state.obstacles[i]))}
    goal = (int(state.goal[i, 0]), int(state.goal[i, 1]))
    agent = (int(state.agent[i, 0]), int(state.agent[i, 1]))
    movers = [(int(r), int(c)) for r, c in state.others[i]]
    return obstacles, goal, agent, movers


def oracle_for(cfg: GridNavConfig, state: core.EnvState, i: int, action: int) -> Outcome:
    obstacles, goal, agent, movers = env_view(state, i)
    return oracle_step(cfg, obstacles, goal, agent, movers, int(state.seed[i]), int(state.episode[i]),
                       int(state.steps[i]), int(action))


def assert_matches(expected: Outcome, new_state, reward, terminated, truncated, info, i, context=""):
    got_agent = (int(new_state.agent[i, 0]), int(new_state.agent[i, 1]))
    got_movers = [(int(r), int(c)) for r, c in new_state.others[i]]
    assert got_agent == expected.agent, f"agent {context}"
    assert got_movers == expected.movers, f"movers {context}"
    assert float(reward[i]) == pytest.approx(expected.reward, abs=1e-12), f"reward {context}"
    assert bool(terminated[i]) == expected.terminated, f"terminated {context}"
    assert bool(truncated[i]) == expected.truncated, f"truncated {context}"
    assert bool(info["success"][i]) == expected.success, f"success {context}"
    assert bool(info["collision"][i]) == expected.collision, f"collision {context}"
    assert int(info["collision_cause"][i]) == expected.cause, f"collision_cause {context}"


# ---------------------------------------------------------------------------------------------------
# Random maps: the core agrees with the oracle on every step
# ---------------------------------------------------------------------------------------------------

RANDOM_CONFIGS = {
    "default": GridNavConfig(),
    "dense_8x8": GridNavConfig(height=8, width=8, n_obstacles=15, n_agents=8, max_steps=60),
    "crowded_5x5": GridNavConfig(height=5, width=5, n_obstacles=4, n_agents=10, max_steps=40),
    "wall_is_obstacle": GridNavConfig(height=6, width=6, n_obstacles=6, n_agents=4, wall_is_obstacle=True),
    "collision_goes_on": GridNavConfig(height=7, width=7, n_obstacles=8, n_agents=6, collision_ends_episode=False,
                                       max_steps=80),
    "non_square_5x12": GridNavConfig(height=5, width=12, n_obstacles=12, n_agents=5, max_steps=50),
    "rewards_changed": GridNavConfig(height=6, width=8, n_obstacles=9, n_agents=4, reward_goal=3.5,
                                     reward_collision=-2.25, reward_step=-0.125, max_steps=30,
                                     collision_ends_episode=False, wall_is_obstacle=True),
    "far_goal_no_movers": GridNavConfig(height=9, width=4, n_obstacles=5, n_agents=0, min_goal_distance=8),
}

B = 12
STEPS = 400


def random_actions(rng: np.random.Generator, state: core.EnvState) -> np.ndarray:
    """Uniform actions, but half the time one towards the goal, so that successes happen too."""
    actions = rng.integers(0, 4, size=state.batch_size)
    d_row = state.goal[:, 0] - state.agent[:, 0]
    d_col = state.goal[:, 1] - state.agent[:, 1]
    greedy = np.where(rng.random(state.batch_size) < 0.5,
                      np.where(d_row < 0, UP, DOWN), np.where(d_col < 0, LEFT, RIGHT))
    greedy = np.where(d_row == 0, np.where(d_col < 0, LEFT, RIGHT), greedy)
    greedy = np.where(d_col == 0, np.where(d_row < 0, UP, DOWN), greedy)
    return np.where(rng.random(state.batch_size) < 0.5, greedy, actions).astype(np.int64)


@pytest.mark.parametrize("name", sorted(RANDOM_CONFIGS))
def test_core_step_matches_the_oracle_on_random_maps(name):
    cfg = RANDOM_CONFIGS[name]
    params = core.make_params(cfg)
    seeds = np.arange(B) * 7919 + 17 + 1000 * sorted(RANDOM_CONFIGS).index(name)
    state = core.reset(params, seeds)
    rng = np.random.default_rng(sorted(RANDOM_CONFIGS).index(name))
    done = np.zeros(B, dtype=bool)
    seen = {"collision": 0, "agent": 0, "success": 0, "truncated": 0}
    for t in range(STEPS):
        actions = random_actions(rng, state)
        expected = {i: oracle_for(cfg, state, i, actions[i]) for i in range(B) if not done[i]}
        new_state, reward, terminated, truncated, info = core.step(state, actions, autoreset=done)
        for i in range(B):
            if done[i]:
                # The autoreset step lays out the next episode instead (reward 0, not done).
                fresh = core.reset(params, [int(state.seed[i])], [int(state.episode[i]) + 1])
                assert np.array_equal(new_state.agent[i], fresh.agent[0])
                assert np.array_equal(new_state.goal[i], fresh.goal[0])
                assert np.array_equal(new_state.others[i], fresh.others[0])
                assert np.array_equal(new_state.obstacles[i], fresh.obstacles[0])
                assert new_state.steps[i] == 0 and new_state.episode[i] == state.episode[i] + 1
                assert reward[i] == 0.0 and not terminated[i] and not truncated[i]
                continue
            e = expected[i]
            assert_matches(e, new_state, reward, terminated, truncated, info, i,
                           context=f"({name}, env {i}, t {t}, seed {state.seed[i]}, episode {state.episode[i]}, "
                                   f"step {state.steps[i]}, action {actions[i]})")
            # The map itself never changes during an episode.
            assert np.array_equal(new_state.obstacles[i], state.obstacles[i])
            assert np.array_equal(new_state.goal[i], state.goal[i])
            seen["collision"] += e.collision
            seen["agent"] += e.cause == AGENT
            seen["success"] += e.success
            seen["truncated"] += e.truncated
        done = np.asarray(terminated | truncated) & ~done
        state = new_state
    # The comparison exercised the interesting branches (for the configs where they can happen).
    if cfg.n_agents:
        assert seen["agent"] > 0, seen
    assert seen["collision"] > 0 or cfg.n_obstacles == 0, seen
    assert seen["success"] + seen["truncated"] > 0, seen


def test_core_step_matches_the_oracle_without_autoreset_when_collisions_go_on():
    """`collision_ends_episode=False`: long episodes where the agent is put back again and again."""
    cfg = GridNavConfig(height=4, width=4, n_obstacles=3, n_agents=6, collision_ends_episode=False,
                        max_steps=10_000, reward_goal=0.0)
    params = core.make_params(cfg)
    state = core.reset(params, np.arange(8) + 424242)
    rng = np.random.default_rng(5)
    alive = np.ones(8, dtype=bool)
    for t in range(300):
        actions = rng.integers(0, 4, size=8)
        expected = {i: oracle_for(cfg, state, i, actions[i]) for i in range(8)}
        new_state, reward, terminated, truncated, info = core.step(state, actions)
        for i in range(8):
            if alive[i]:
                assert_matches(expected[i], new_state, reward, terminated, truncated, info, i, context=f"t {t} env {i}")
                if terminated[i]:
                    alive[i] = False
        state = new_state


# ---------------------------------------------------------------------------------------------------
# Hand-made scenarios on text maps
# ---------------------------------------------------------------------------------------------------


def find_seed(wanted: dict[tuple[int, int], set[int] | int], episode: int = 0, limit: int = 100_000) -> int:
    """The smallest seed whose movers take the wanted directions: {(step_index, mover): direction(s)}."""
    for seed in range(limit):
        ok = True
        for (step_index, mover), directions in wanted.items():
            allowed = {directions} if isinstance(directions, int) else set(directions)
            if mover_direction(seed, episode, step_index, mover) not in allowed:
                ok = False
                break
        if ok:
            return seed
    raise AssertionError(f"no seed below {limit} gives {wanted}")


def run_layout(layout: str, actions: list[int], seed: int = 0, **overrides):
    """Reset a text map with `seed` and apply `actions`; return the config and (state, reward, ...) per step."""
    cfg = GridNavConfig(layout=layout, **overrides)
    params = core.make_params(cfg)
    state = core.reset(params, [seed])
    results = []
    for action in actions:
        expected = oracle_for(cfg, state, 0, action)
        state, reward, terminated, truncated, info = core.step(state, np.array([action]))
        assert_matches(expected, state, reward, terminated, truncated, info, 0, context=f"{layout!r} {action}")
        results.append((state, float(reward[0]), bool(terminated[0]), bool(truncated[0]),
                        {k: v[0] for k, v in info.items()}))
    return cfg, results


def agent_of(state):
    return (int(state.agent[0, 0]), int(state.agent[0, 1]))


def movers_of(state):
    return [(int(r), int(c)) for r, c in state.others[0]]


def test_text_map_reset_places_everything_where_the_map_says():
    cfg = GridNavConfig(layout="""
        A.X.
        .o.o
        X..G
    """)
    state = core.reset(core.make_params(cfg), [3])
    assert (cfg.height, cfg.width, cfg.n_obstacles, cfg.n_agents) == (3, 4, 2, 2)
    assert agent_of(state) == (0, 0)
    assert tuple(state.goal[0]) == (2, 3)
    assert movers_of(state) == [(1, 1), (1, 3)]  # reading order is index order
    assert {(int(r), int(c)) for r, c in zip(*np.nonzero(state.obstacles[0]))} == {(0, 2), (2, 0)}
    assert state.steps[0] == 0


def test_agent_walking_into_an_obstacle_collides_and_stays():
    cfg, [(state, reward, terminated, truncated, info)] = run_layout("AX\n.G", [RIGHT])
    assert agent_of(state) == (0, 0)
    assert info["collision"] and info["collision_cause"] == OBSTACLE
    assert core.COLLISION_CAUSES[info["collision_cause"]] == "obstacle"
    assert reward == pytest.approx(cfg.reward_step + cfg.reward_collision)
    assert terminated and not truncated and not info["success"]


def test_wall_bump_is_no_collision_by_default():
    cfg, [(state, reward, terminated, truncated, info)] = run_layout("A.G", [UP])
    assert agent_of(state) == (0, 0)
    assert not info["collision"] and info["collision_cause"] == NONE
    assert reward == pytest.approx(cfg.reward_step)
    assert not terminated and not truncated


def test_wall_bump_collides_with_wall_is_obstacle():
    cfg, results = run_layout("A.G", [LEFT], wall_is_obstacle=True)
    state, reward, terminated, truncated, info = results[0]
    assert agent_of(state) == (0, 0)
    assert info["collision"] and info["collision_cause"] == WALL
    assert core.COLLISION_CAUSES[info["collision_cause"]] == "wall"
    assert reward == pytest.approx(cfg.reward_step + cfg.reward_collision)
    assert terminated and not truncated


def test_reaching_the_goal_is_success():
    cfg, [(state, reward, terminated, truncated, info)] = run_layout("AG", [RIGHT], reward_goal=2.0,
                                                                      reward_step=-0.5)
    assert agent_of(state) == (0, 1)
    assert info["success"] and not info["collision"] and info["collision_cause"] == NONE
    assert reward == pytest.approx(-0.5 + 2.0)
    assert terminated and not truncated


def test_reaching_the_goal_on_the_last_step_is_terminated_not_truncated():
    _, results = run_layout("A.G", [RIGHT, RIGHT], max_steps=2)
    state, reward, terminated, truncated, info = results[-1]
    assert info["success"] and terminated and not truncated


def test_mover_stepping_into_the_agents_new_cell_is_an_agent_collision():
    layout = """
        A.o
        ...
        ..G
    """
    seed = find_seed({(0, 0): LEFT})
    cfg, [(state, reward, terminated, truncated, info)] = run_layout(layout, [RIGHT], seed=seed)
    assert movers_of(state) == [(0, 1)]
    assert agent_of(state) == (0, 0)  # put back on its previous cell
    assert info["collision"] and info["collision_cause"] == AGENT
    assert core.COLLISION_CAUSES[info["collision_cause"]] == "agent"
    assert reward == pytest.approx(cfg.reward_step + cfg.reward_collision)
    assert terminated and not truncated and not info["success"]


def test_mover_stepping_onto_a_standing_agent_is_an_agent_collision():
    layout = """
        Ao.
        ...
        ..G
    """
    seed = find_seed({(0, 0): LEFT})
    _, [(state, reward, terminated, truncated, info)] = run_layout(layout, [UP], seed=seed)  # wall bump: stays
    assert movers_of(state) == [(0, 0)] and agent_of(state) == (0, 0)
    assert info["collision_cause"] == AGENT and terminated


def test_agent_and_mover_swapping_cells_collide():
    layout = """
        Ao.
        ...
        ..G
    """
    seed = find_seed({(0, 0): LEFT})
    cfg, [(state, reward, terminated, truncated, info)] = run_layout(layout, [RIGHT], seed=seed)
    assert movers_of(state) == [(0, 0)]
    assert agent_of(state) == (0, 0)
    assert info["collision"] and info["collision_cause"] == AGENT
    assert reward == pytest.approx(cfg.reward_step + cfg.reward_collision)
    assert terminated


def test_agent_entering_a_cell_its_mover_leaves_is_no_collision():
    layout = """
        Ao.
        ...
        ..G
    """
    seed = find_seed({(0, 0): {DOWN, RIGHT}})
    cfg, [(state, reward, terminated, truncated, info)] = run_layout(layout, [RIGHT], seed=seed)
    assert agent_of(state) == (0, 1)
    assert movers_of(state) in ([(1, 1)], [(0, 2)])
    assert not info["collision"] and reward == pytest.approx(cfg.reward_step) and not terminated


def test_mover_never_enters_the_goal():
    layout = """
        A..
        .oG
        ...
    """
    seed = find_seed({(0, 0): RIGHT})
    _, [(state, reward, terminated, truncated, info)] = run_layout(layout, [LEFT], seed=seed)
    assert movers_of(state) == [(1, 1)]
    assert agent_of(state) == (0, 0) and not info["collision"] and not terminated


def test_mover_stays_off_the_grid_and_off_obstacles():
    seed = find_seed({(0, 0): UP, (0, 1): RIGHT})
    layout = """
        o.A
        .oX
        ..G
    """
    _, [(state, *_rest)] = run_layout(layout, [UP], seed=seed)
    assert movers_of(state) == [(0, 0), (1, 1)]


def test_movers_see_earlier_movers_new_cells_and_later_movers_old_cells():
    # Mover 0 at (1,0) goes right to (1,1), the cell mover 1 leaves later: mover 1 has not moved yet,
    # so mover 0 stays; mover 1 then moves up...
    layout = """
        A...
        oo..
        ...G
    """
    seed = find_seed({(0, 0): RIGHT, (0, 1): UP})
    _, [(state, *_rest)] = run_layout(layout, [LEFT], seed=seed)
    assert movers_of(state) == [(1, 0), (0, 1)]
    # ...and the reverse order: mover 0 leaves first, so mover 1 may take its old cell.
    seed = find_seed({(0, 0): UP, (0, 1): LEFT})
    layout = """
        ...A
        oo..
        ...G
    """
    _, [(state, *_rest)] = run_layout(layout, [RIGHT], seed=seed)
    assert movers_of(state) == [(0, 0), (1, 0)]


def test_two_movers_wanting_the_same_free_cell_first_come_first_served():
    layout = """
        A....
        .o.o.
        ....G
    """
    seed = find_seed({(0, 0): RIGHT, (0, 1): LEFT})
    _, [(state, *_rest)] = run_layout(layout, [UP], seed=seed)
    assert movers_of(state) == [(1, 2), (1, 3)]


def test_truncation_exactly_at_max_steps():
    _, results = run_layout("A...G", [UP, UP, UP], max_steps=3)
    flags = [(terminated, truncated) for _, _, terminated, truncated, _ in results]
    assert flags == [(False, False), (False, False), (False, True)]
    assert [int(state.steps[0]) for state, *_ in results] == [1, 2, 3]
    assert [info["steps"] for *_, info in results] == [1, 2, 3]


def test_collision_that_does_not_end_the_episode_puts_the_agent_back_and_goes_on():
    cfg, results = run_layout("AX\n.G", [RIGHT, DOWN, RIGHT], collision_ends_episode=False, max_steps=10)
    (s0, r0, term0, trunc0, info0), (s1, r1, term1, _, _), (s2, r2, term2, _, info2) = results
    assert agent_of(s0) == (0, 0) and info0["collision_cause"] == OBSTACLE
    assert not term0 and not trunc0
    assert r0 == pytest.approx(cfg.reward_step + cfg.reward_collision)
    assert agent_of(s1) == (1, 0) and not term1 and r1 == pytest.approx(cfg.reward_step)
    assert agent_of(s2) == (1, 1) and term2 and info2["success"]
    assert r2 == pytest.approx(cfg.reward_step + cfg.reward_goal)


def test_agent_collision_that_does_not_end_the_episode_puts_the_agent_back():
    layout = """
        A.o
        ...
        ..G
    """
    seed = find_seed({(0, 0): LEFT})
    cfg, [(state, reward, terminated, truncated, info)] = run_layout(
        layout, [RIGHT], seed=seed, collision_ends_episode=False)
    assert agent_of(state) == (0, 0) and movers_of(state) == [(0, 1)]
    assert info["collision_cause"] == AGENT and not terminated and not truncated


def test_obstacle_collision_takes_precedence_over_a_mover_entering_the_agents_cell():
    # The agent bumps into X and stays on (0,1); the mover steps onto (0,1) as well: one collision,
    # reported as "obstacle" (the agent never left its cell).
    layout = """
        oAX
        ...
        ..G
    """
    seed = find_seed({(0, 0): RIGHT})
    cfg, [(state, reward, terminated, truncated, info)] = run_layout(layout, [RIGHT], seed=seed)
    assert info["collision_cause"] == OBSTACLE
    assert reward == pytest.approx(cfg.reward_step + cfg.reward_collision)
