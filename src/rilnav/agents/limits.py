"""Bounds and memory of training runs.

Bounds: the fields whose limits follow from the seed ranges (a DQN's envs start on one dataset's training maps;
RIL's validation maps are split into one block per purpose, and a block must not spill into the next) or from
the training loop (updates start once the replay buffer holds `learning_starts` transitions).
Memory: an estimate of the bytes a run holds at its peak (networks with their gradients and optimiser state,
the replay buffer, batches, the episodes played at once), compared with what this process may allocate
(`rilnav.memory`) before anything is written. Networks are measured on torch's meta device: their parameters
and activations are counted without allocating them or drawing a random number.
"""

from __future__ import annotations

import math
from dataclasses import replace
from functools import lru_cache
from typing import TYPE_CHECKING, Any

import numpy as np

from rilnav.env.config import GridNavConfig
from rilnav.memory import Need, require_memory
from rilnav.rollout import batch_need
from rilnav.seeds import DATASET_STRIDE
from rilnav.worlds import World

if TYPE_CHECKING:
    from rilnav.agents.il import BCConfig
    from rilnav.agents.registry import Algorithm
    from rilnav.agents.ril import RILConfig
    from rilnav.agents.rl import DQNConfig
    from rilnav.demos import Demonstrations

FLOAT = 4
TRAINED_COPIES = 5
"""Float copies of a trained network's parameters: the weights, their gradients, Adam's two moments, and the
target network (DQN) or the best epoch's weights (BC)."""
_ROW = 16
"""Bytes of a stored transition besides its observations (action, return, discount)."""
_ACCURACY_ROWS = 4096
"""Observations BC scores at once when it measures its agreement with the expert (`il.accuracy`)."""


# -- bounds ------------------------------------------------------------------------------------------------


def check_dqn(config: DQNConfig) -> None:
    """DQN's bounds beyond each field's type: envs start on distinct training maps of one dataset, and updates
    can only start if the replay buffer can hold `learning_starts` transitions."""
    if config.num_envs > DATASET_STRIDE:
        raise ValueError(f"num_envs={config.num_envs} is too large: allowed 1..{DATASET_STRIDE} (the envs start on "
                         "distinct training maps of one dataset seed)")
    if config.learning_starts > config.buffer_size:
        raise ValueError(f"learning_starts={config.learning_starts} exceeds buffer_size={config.buffer_size}: the "
                         "buffer could never hold that many transitions, so no update would ever run")


def check_ril(config: RILConfig) -> None:
    """RIL's validation maps come in blocks, one per purpose (fine-tuning, DAgger, gate fitting, selection):
    what a purpose draws must fit its block, or a map would serve two purposes."""
    from rilnav.agents.ril import _DAGGER, _FINE_TUNE, _GATE_TRAIN, _SELECTION

    if config.fine_tune_episodes and config.dqn.num_envs > _DAGGER - _FINE_TUNE:
        raise ValueError(f"dqn.num_envs={config.dqn.num_envs} is too large for RIL's fine-tuning: it plays on "
                         f"{_DAGGER - _FINE_TUNE} validation maps at most (fine_tune_episodes=0 skips it)")
    if config.dagger_rounds * config.dagger_maps > _GATE_TRAIN - _DAGGER:
        raise ValueError(f"dagger_rounds={config.dagger_rounds} x dagger_maps={config.dagger_maps} is too large: "
                         f"DAgger has {_GATE_TRAIN - _DAGGER} validation maps in all")
    if config.gate.train_maps > _SELECTION - _GATE_TRAIN:
        raise ValueError(f"gate.train_maps={config.gate.train_maps} is too large: allowed 1.."
                         f"{_SELECTION - _GATE_TRAIN} (the gate's block of validation maps)")
    if config.gate.selection_maps > DATASET_STRIDE - _SELECTION:
        raise ValueError(f"gate.selection_maps={config.gate.selection_maps} is too large: allowed 1.."
                         f"{DATASET_STRIDE - _SELECTION} (the selection block of validation maps)")


# -- what the networks take ----------------------------------------------------------------------------


@lru_cache(maxsize=32)
def network_size(world: World) -> tuple[int, int, int]:
    """(parameters, floats per row a training pass keeps, floats per row an inference pass peaks at) of the
    world's network (Q and policy networks share the architecture), measured on the meta device. Training keeps
    every layer's input and output for the backward pass; inference about one layer's at a time."""
    import torch

    from rilnav.agents.networks import QNetwork

    layers: list[int] = []

    def count(module: torch.nn.Module, inputs: tuple, output: torch.Tensor) -> None:
        layers.append(sum(x.numel() for x in inputs if isinstance(x, torch.Tensor)) + output.numel())

    with torch.device("meta"):
        network = QNetwork(world)
        for module in network.modules():
            if not any(module.children()):
                module.register_forward_hook(count)
        dtype = torch.float32 if world.observation_dtype.kind == "f" else torch.uint8
        network(torch.zeros((1, *world.observation_shape), dtype=dtype))
    parameters = sum(p.numel() for p in network.parameters())
    inputs = 3 * int(np.prod(world.observation_shape))  # the observation as floats, and its re-centred copies
    return parameters, sum(layers) + inputs, max(layers) + inputs


def observation_fields(world: World) -> str:
    """The fields that set the size of the world's observations, hence of its networks."""
    config = getattr(world, "config", None)
    if isinstance(config, GridNavConfig):
        return "view_size" if config.obs_mode == "egocentric" else "height, width (grid observations)"
    return "the env's observation size"


def networks_need(world: World, copies: float, what: str = "networks") -> Need:
    """`copies` float copies of the world's network's parameters."""
    return Need(what, int(copies * FLOAT * network_size(world)[0]), observation_fields(world))


def row_bytes(world: World, training: bool = False) -> int:
    """Activation bytes of one observation in a forward pass of the world's network (kept for backward when
    `training`)."""
    _, kept, peak = network_size(world)
    return FLOAT * (kept if training else peak)


def forward_need(world: World, rows: int, networks: int, what: str, fields: str) -> Need:
    """The activations of `networks` inference passes on `rows` observations at once."""
    return Need(what, rows * networks * row_bytes(world), fields)


def played_need(world: World, episodes: int, networks: int, fields: str) -> list[Need]:
    """A batch of `episodes` episodes played at once by a policy of `networks` networks."""
    return [batch_need(world, episodes, fields),
            forward_need(world, episodes, networks, f"forward passes on {episodes} observations", fields)]


# -- data that grows with the steps played --------------------------------------------------------------


def typical_steps(world: World) -> int:
    """A typical expert episode's length, for data that grows with the steps played: GridNav's mean Manhattan
    distance between two cells, (H + W) / 3; other worlds one step (their lengths are unknown up front)."""
    config = getattr(world, "config", None)
    if isinstance(config, GridNavConfig):
        return max(1, min(world.max_steps, (config.height + config.width) // 3))
    return 1


def expected_transitions(world: World, episodes: int) -> int:
    """Transitions expected in `episodes` expert demonstrations (see `typical_steps`)."""
    return episodes * typical_steps(world)


def demos_need(world: World, transitions: int) -> Need:
    """Demonstrations still to be collected: their observations (recorded, then joined) and labels."""
    return Need("demonstrations", 2 * transitions * (world.observation_bytes + _ROW),
                f"num_demos; {observation_fields(world)}")


# -- training runs ----------------------------------------------------------------------------------------


def replay_rows(world: World, config: DQNConfig, prefill: int = 0) -> int:
    """The most transitions the replay buffer will hold: `buffer_size`, or what the budget can collect when
    that is less (the buffer grows with the transitions stored)."""
    envs = config.num_envs
    collected = math.inf
    if config.episodes is not None:  # finished episodes overshoot by < num_envs, and num_envs are in flight
        collected = (config.episodes + 2 * envs) * world.max_steps
    if config.iterations is not None:  # updates start at learning_starts (n-step lag), then replay_ratio a step
        collected = min(collected, config.learning_starts + envs * (config.n_step + 3)
                        + math.ceil(config.iterations / config.replay_ratio))
    return int(min(config.buffer_size, prefill + collected))


def dqn_needs(world: World, config: DQNConfig, transitions: int = 0, prefill: int = 0) -> list[Need]:
    """A DQN run: networks, replay buffer (with `prefill` demonstration transitions), update batches, envs."""
    obs, pending = world.observation_bytes, min(config.n_step, world.max_steps) * world.observation_bytes
    update = 4 * obs + row_bytes(world, training=True) + 2 * row_bytes(world)  # sampled rows, 1 + 2 passes
    acting = world.episode_bytes + 3 * obs + row_bytes(world) + pending
    rows, size = replay_rows(world, config, prefill), observation_fields(world)
    held = "buffer_size" if rows == config.buffer_size else "the training budget"
    return [networks_need(world, TRAINED_COPIES),
            Need("replay buffer", rows * (2 * obs + _ROW), f"{held}; {size}"),
            Need("update batches", config.batch_size * update, f"batch_size; {size}"),
            Need("training envs", config.num_envs * acting, f"num_envs; {size}")]


def bc_needs(world: World, config: BCConfig, transitions: int) -> list[Need]:
    """Behaviour cloning: network, the split and tensor copies of the demonstrations, batches."""
    obs = world.observation_bytes
    batches = config.batch_size * (2 * obs + row_bytes(world, training=True)) + _ACCURACY_ROWS * row_bytes(world)
    return [networks_need(world, TRAINED_COPIES),
            Need("copies of the demonstrations", 2 * transitions * (obs + _ROW),
                 f"the demonstrations' size; {observation_fields(world)}"),
            Need("training batches", batches, f"batch_size; {observation_fields(world)}")]


def ril_needs(world: World, config: RILConfig, transitions: int) -> list[Need]:
    """RIL: the networks it keeps, plus its largest phase (RL training, fine-tuning, BC, DAgger, the gate's fit,
    the selection maps)."""
    obs, steps, gate = world.observation_bytes, typical_steps(world), config.gate
    dagger_rows = transitions + config.dagger_rounds * config.dagger_maps * steps
    phases = [dqn_needs(world, config.dqn, prefill=transitions if config.variant == "guided" else 0),
              bc_needs(world, config.bc, transitions),
              [*played_need(world, config.dagger_maps, 2, "dagger_maps"),
               Need("DAgger's labelled states", 3 * dagger_rows * (obs + _ROW), "dagger_rounds, dagger_maps")],
              gate_needs(world, gate, steps),
              played_need(world, gate.selection_maps, 2, "gate.selection_maps")]
    if config.fine_tune_episodes:  # (its replay buffer holds what the fine-tuning episodes collect)
        phases.append(dqn_needs(world, replace(config.dqn, episodes=config.fine_tune_episodes, iterations=None,
                                               learning_starts=min(config.dqn.learning_starts, 500))))
    peak = max(phases, key=lambda needs: sum(need.bytes for need in needs))
    return [networks_need(world, 2, "the trained parts' networks"), *peak]


def gate_needs(world: World, gate: Any, steps: int) -> list[Need]:
    """The gate's fit: CEM plays every candidate on every map at once; counterfactual training keeps the saved
    disagreement states and their labels' features, and plays a chunk of branched episodes at a time, or its
    candidate gates (two per L2 strength) on every fitting map at once, whichever is more."""
    from rilnav.agents.counterfactual import CHUNK
    from rilnav.agents.networks import HIDDEN

    features = Need("the gate's features", gate.train_maps * steps * 2 * HIDDEN * FLOAT, "gate.train_maps")
    if gate.method == "cem":
        return [*played_need(world, gate.population * gate.train_maps, 2, "gate.population x gate.train_maps"),
                features]
    branched = min(CHUNK, gate.states * 2 * gate.rollouts)
    candidates = 2 * len(gate.l2) * gate.train_maps
    labelled = gate.rounds * gate.states
    played = played_need(world, branched, 2, "gate.states x gate.rollouts") if branched > candidates else \
        played_need(world, candidates, 2, "len(gate.l2) x gate.train_maps")
    return [*played, features,
            Need("the saved disagreement states", labelled * (world.episode_bytes + 2 * HIDDEN * FLOAT),
                 "gate.rounds x gate.states")]


def qtable_needs(world: World, config: Any, transitions: int = 0) -> list[Need]:
    """Tabular Q-learning (a GridNav fixed map): the table, one row of 4 float64 per cell."""
    grid = world.config
    return [Need("Q-table", grid.height * grid.width * 4 * 8, "height, width")]


def training_needs(entry: Algorithm, world: World, settings: Any, demos: Demonstrations | None = None,
                   num_demos: int | None = None) -> list[Need]:
    """What training `entry` with `settings` holds: its registry estimate, and the demonstrations still to be
    collected ([] for an algorithm without an estimate)."""
    if entry.memory is None:
        return []
    if not entry.demonstrations:
        return entry.memory(world, settings, 0)
    if demos is not None:
        return entry.memory(world, settings, demos.n_transitions)
    from rilnav.agents.api import DEFAULT_NUM_DEMOS

    transitions = expected_transitions(world, DEFAULT_NUM_DEMOS if num_demos is None else num_demos)
    return [demos_need(world, transitions), *entry.memory(world, settings, transitions)]


def check_training(entry: Algorithm, world: World, settings: Any, demos: Demonstrations | None = None,
                   num_demos: int | None = None) -> None:
    """Refuse, in one line, a training run whose estimate exceeds what this process may allocate."""
    require_memory(training_needs(entry, world, settings, demos, num_demos), f"training {entry.name}")


def evaluation_needs(policy: object, world: World, maps: int, fields: str = "n_maps") -> list[Need]:
    """Evaluating `policy` on `maps` maps at once: the batch, and its networks' forward pass on every map."""
    from rilnav.agents.arbitration import ThresholdPolicy
    from rilnav.agents.gate import IntegratedPolicy
    from rilnav.agents.policies import NetworkPolicy

    two = isinstance(policy, (IntegratedPolicy, ThresholdPolicy))
    networks = 2 if two else 1 if isinstance(policy, NetworkPolicy) else 0
    return played_need(world, maps, networks, fields)
