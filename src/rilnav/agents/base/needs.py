"""Memory of training runs and evaluations: an estimate of the bytes a run holds at its peak (networks with their
gradients and optimiser state, replay, batches, the episodes played at once), compared with what this process may
allocate (`rilnav.memory`) before anything is written. Each algorithm's config adds up its own parts from the
pieces here (`LearnerConfig.needs`). Networks are measured on torch's meta device: their parameters and
activations are counted without allocating them or drawing a random number."""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np
import torch

from rilnav.agents.base.entry import DEFAULT_NUM_DEMOS, Algorithm
from rilnav.agents.base.networks import DEFAULT_HIDDEN, QNetwork
from rilnav.demos import Demonstrations
from rilnav.env.config import GridNavConfig
from rilnav.memory import Need, require_memory
from rilnav.rollout import batch_need
from rilnav.worlds import World

FLOAT = 4
TRAINED_COPIES = 5
"""Float copies of a trained network's parameters: the weights, their gradients, Adam's two moments, and the
target network (DQN) or the best epoch's weights (BC)."""
TRANSITION_BYTES = 16
"""Bytes of a stored transition besides its observations (action, return, discount)."""
ACCURACY_ROWS = 4096
"""Observations BC scores at once when it measures its agreement with the expert (`bc.accuracy`)."""


# -- what the networks take ----------------------------------------------------------------------------


@lru_cache(maxsize=32)
def network_size(world: World, hidden: tuple[int, ...] = DEFAULT_HIDDEN) -> tuple[int, int, int]:
    """(parameters, floats per row a training pass keeps, floats per row an inference pass peaks at) of the
    world's network (Q and policy networks share the architecture), measured on the meta device. Training keeps
    every layer's input and output for the backward pass; inference about one layer's at a time."""
    layers: list[int] = []

    def count(module: torch.nn.Module, inputs: tuple, output: torch.Tensor) -> None:
        layers.append(sum(x.numel() for x in inputs if isinstance(x, torch.Tensor)) + output.numel())

    with torch.device("meta"):
        network = QNetwork(world, hidden)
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


def networks_need(world: World, copies: float, what: str = "networks", hidden: tuple[int, ...] = DEFAULT_HIDDEN
                  ) -> Need:
    """`copies` float copies of the parameters of the world's network with these widths."""
    return Need(what, int(copies * FLOAT * network_size(world, tuple(hidden))[0]), observation_fields(world))


def row_bytes(world: World, training: bool = False, hidden: tuple[int, ...] = DEFAULT_HIDDEN) -> int:
    """Activation bytes of one observation in a forward pass of the world's network (kept for backward when
    `training`)."""
    _, kept, peak = network_size(world, tuple(hidden))
    return FLOAT * (kept if training else peak)


def forward_need(world: World, rows: int, networks: int, what: str, fields: str,
                 hidden: tuple[int, ...] = DEFAULT_HIDDEN) -> Need:
    """The activations of `networks` inference passes on `rows` observations at once."""
    return Need(what, rows * networks * row_bytes(world, hidden=hidden), fields)


def played_need(world: World, episodes: int, networks: int, fields: str, hidden: tuple[int, ...] = DEFAULT_HIDDEN
                ) -> list[Need]:
    """A batch of `episodes` episodes played at once by a policy of `networks` networks."""
    return [batch_need(world, episodes, fields),
            forward_need(world, episodes, networks, f"forward passes on {episodes} observations", fields, hidden)]


def widest(*hidden: tuple[int, ...]) -> tuple[int, ...]:
    """Of several networks' widths, those of the largest (an estimate for a policy of networks of both)."""
    return max(hidden, key=sum)


def heaviest(*phases: list[Need]) -> list[Need]:
    """The phase that holds the most bytes (phases of a run follow one another)."""
    return max(phases, key=lambda needs: sum(need.bytes for need in needs))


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
    return Need("demonstrations", 2 * transitions * (world.observation_bytes + TRANSITION_BYTES),
                f"num_demos; {observation_fields(world)}")


# -- training runs and evaluations ----------------------------------------------------------------------


def training_needs(entry: Algorithm, world: World, settings: Any, demos: Demonstrations | None = None,
                   num_demos: int | None = None) -> list[Need]:
    """What training `entry` with `settings` holds: its config's estimate, and the demonstrations still to be
    collected ([] for a config without an estimate)."""
    if not entry.demonstrations:
        return settings.needs(world, 0) or []
    if demos is not None:
        return settings.needs(world, demos.n_transitions) or []
    transitions = expected_transitions(world, DEFAULT_NUM_DEMOS if num_demos is None else num_demos)
    needs = settings.needs(world, transitions)
    return [] if needs is None else [demos_need(world, transitions), *needs]


def check_training(entry: Algorithm, world: World, settings: Any, demos: Demonstrations | None = None,
                   num_demos: int | None = None) -> None:
    """Refuse, in one line, a training run whose estimate exceeds what this process may allocate."""
    require_memory(training_needs(entry, world, settings, demos, num_demos), f"training {entry.name}")


def together(needs: list[Need], seeds: int) -> list[Need]:
    """`needs` of one seed's run, for `seeds` seeds trained together in one process (`rilnav.agents.api.train_group`):
    each part held once per seed."""
    if seeds == 1:
        return needs
    return [Need(f"{need.what} x {seeds} seeds", need.bytes * seeds, f"{need.fields}; seeds trained together")
            for need in needs]


def check_group_training(entry: Algorithm, world: World, settings: Any, demos: list, num_demos: int | None) -> None:
    """Refuse, in one line, seeds trained together whose runs would not fit in memory side by side."""
    needs = [need for given in demos for need in training_needs(entry, world, settings, given, num_demos)]
    require_memory(needs if len(demos) > 1 else training_needs(entry, world, settings, demos[0], num_demos),
                   f"training {entry.name} for {len(demos)} seed(s) together")


def network_count(policy: object) -> int:
    """The networks a forward pass of `policy` runs: its `networks` if it says, else the torch modules among its
    attributes and those of its parts (an RL and an IL policy, say)."""
    declared = getattr(policy, "networks", None)
    if isinstance(declared, int):
        return declared
    attributes = list(getattr(policy, "__dict__", {}).values())
    parts = [vars(value) for value in attributes
             if hasattr(value, "__dict__") and not isinstance(value, torch.nn.Module)]
    values = attributes + [value for part in parts for value in part.values()]
    return len({id(value) for value in values if isinstance(value, torch.nn.Module)})


def evaluation_needs(policy: object, world: World, maps: int, fields: str = "n_maps") -> list[Need]:
    """Evaluating `policy` on `maps` maps at once: the batch, and its networks' forward pass on every map (the
    widest of its networks' widths)."""
    network = getattr(policy, "network", None) or getattr(getattr(policy, "rl", None), "network", None)
    hidden = getattr(network, "hidden", DEFAULT_HIDDEN)
    return played_need(world, maps, network_count(policy), fields, hidden)
