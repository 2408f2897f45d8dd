"""The world interface: what a learner needs from a world, and nothing of any world's internals.

A world gives observation and action spaces (`Discrete(n)` actions, any n), the train/validation/test seed
ranges, batches of seeded episodes stepped together (`episodes`: the one rollout loop plays these), a Gymnasium
vector env with NEXT_STEP autoreset for online learners (`vector_env`), and optionally an expert that labels
the states of a running batch, snapshots of a batch's state, and symmetries of its observations. How the world
reads success and collision from a step is its own business: every step reports both.
"""

from __future__ import annotations

import copy
import hashlib
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from gymnasium import spaces
from gymnasium.vector import VectorEnv

from rilnav import seeds as seed_ranges
from rilnav.env.symmetry import Symmetries
from rilnav.policy import StatePolicy


@dataclass(frozen=True)
class StepOutcome:
    """Per-env outcome of one step of a batch of episodes."""

    reward: np.ndarray
    """(B,) float64."""
    terminated: np.ndarray
    """(B,) bool."""
    truncated: np.ndarray
    """(B,) bool."""
    success: np.ndarray
    """(B,) bool: the episode reached its goal on this step."""
    collision: np.ndarray
    """(B,) bool: the step had a collision (what counts as one is the world's rule)."""


@dataclass(frozen=True)
class StateSnapshot:
    """A copy of a batch's live state and its observations (what `World.snapshot` returns where it can)."""

    state: Any
    observations: np.ndarray


class EpisodeBatch(Protocol):
    """B seeded episodes stepped together, one per seed; finished episodes keep their last observation."""

    size: int
    state: Any
    """What a state policy of this world (its expert) reads: GridNav's batched core state, a list of envs..."""

    def observations(self) -> np.ndarray:
        """(B, *observation shape): every env's current observation."""
        ...

    def step(self, actions: np.ndarray, active: np.ndarray) -> StepOutcome:
        """Step the envs where `active` with `actions` (B,); the others' outcomes are meaningless."""
        ...


class SeedRanges:
    """Disjoint seed ranges for training, validation and test maps (docs/environment.md, "Evaluation")."""

    max_dataset_seed = seed_ranges.MAX_DATASET_SEED
    range_size = seed_ranges.RANGE_SIZE
    dataset_stride = seed_ranges.DATASET_STRIDE

    def train(self, n: int, dataset_seed: int = 0) -> np.ndarray:
        return seed_ranges.train_seeds(n, dataset_seed)

    def validation(self, n: int, offset: int = 0) -> np.ndarray:
        return seed_ranges.validation_seeds(n, offset)

    def test(self, n: int = 500, offset: int = 0) -> np.ndarray:
        return seed_ranges.test_seeds(n, offset)


class WorldError(ValueError):
    """A world that cannot be used as asked (unknown id, wrong spaces, no expert...); the message says why."""


FILE_FIELDS = ("demonstrations", "demonstrations_sha256")
"""The keys a world's description gets when its demonstrations come from a file."""


@dataclass(frozen=True)
class DemonstrationsFile:
    """A world's demonstrations as a file (a world file's `demonstrations = "FILE"`): its resolved path, and the
    SHA-256 of its bytes when the world was read, so that results name the data they learned from and a file
    changed since is noticed (`rilnav.expert.collect.file_demonstrations` reads and checks it)."""

    path: str
    sha256: str

    @classmethod
    def of(cls, path: str | Path) -> DemonstrationsFile:
        """The file at `path`, hashed now; a `WorldError` if it cannot be read."""
        resolved = Path(path).expanduser().resolve()
        return cls(str(resolved), file_sha256(resolved))

    def to_dict(self) -> dict[str, str]:
        return dict(zip(FILE_FIELDS, (self.path, self.sha256), strict=True))


def file_sha256(path: str | Path) -> str:
    try:
        with open(path, "rb") as handle:
            return hashlib.file_digest(handle, "sha256").hexdigest()
    except FileNotFoundError:
        raise WorldError(f"demonstrations file {path} does not exist") from None
    except OSError as error:
        raise WorldError(f"demonstrations file {path} cannot be read: {error}") from None


DEMONSTRATORS = ("expert", "blind", "noisy")
"""Who gives a GridNav world's demonstrations and DAgger labels: the expert planner, the planner blind to the
moving agents (`ShortestPathPolicy`), or the expert with a share `demo_noise` of random actions."""
DEMONSTRATOR_FIELDS = ("demonstrator", "demo_noise")
"""The keys a GridNav world's description adds to its config's fields."""


class World(ABC):
    """The interface learners, evaluation and collection see. Subclasses: `GridNavWorld`, `GymWorld`."""

    name: str = "world"
    seeds: SeedRanges = SeedRanges()
    collision_ends_episode: bool = True
    """Whether a collision ends the episode (GridNav: its config says; other worlds: their reading)."""
    success_meaningful: bool = True
    """Whether reaching success is what learning is for here (GridNav, MiniGrid, a Gymnasium env with a reading),
    so that a learner no more successful than random actions did not learn, whatever its return
    (`rilnav.agents.base.quality`)."""
    encoder: str = "auto"
    """A hint for the networks: "auto" (from the observation space) or a world's own ("recentred-planes")."""
    demonstrations: DemonstrationsFile | None = None
    """Where the learners' demonstrations come from when it is a file, not the world's demonstrator (which then
    only labels: DAgger's labels, RIL's DAgger rounds). Part of the world's description (`to_dict`)."""

    @property
    @abstractmethod
    def observation_space(self) -> spaces.Box: ...

    @property
    @abstractmethod
    def action_space(self) -> spaces.Discrete: ...

    @property
    @abstractmethod
    def max_steps(self) -> int:
        """The most steps an episode can take (its truncation)."""

    @abstractmethod
    def episodes(self, seeds: np.ndarray) -> EpisodeBatch:
        """A batch that plays one episode on each seed's map."""

    def copied_episodes(self, seeds: np.ndarray, copies: int) -> EpisodeBatch:
        """`copies` episodes on each seed's map, copy-major (the rows of `episodes(np.tile(seeds, copies))`), for
        scoring several policies on the same maps. A world may let the copies that have taken the same actions
        share one env until they differ (`GymWorld`); the outcomes are those of the tiled batch."""
        return self.episodes(np.tile(np.asarray(seeds), copies))

    @abstractmethod
    def vector_env(self, num_envs: int) -> VectorEnv:
        """A vector env with NEXT_STEP autoreset whose `reset(seed=[...])` seeds env i with seed i and whose
        step info has bool arrays `success` and `collision`."""

    @abstractmethod
    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description; `rilnav.worlds.from_dict` rebuilds the world from it."""

    def with_demonstrations(self, source: DemonstrationsFile | None) -> World:
        """This world with its demonstrations from `source` (None: from its demonstrator), as a copy."""
        world = copy.copy(self)
        world.demonstrations = source
        return world

    def file_fields(self) -> dict[str, str]:
        """What `to_dict` adds for a demonstrations file (nothing without one); every `to_dict` includes it."""
        return {} if self.demonstrations is None else self.demonstrations.to_dict()

    def environment(self) -> dict[str, Any]:
        """The world's description without who demonstrates (its demonstrator, its file): what a learner that
        takes no demonstrations sees, and what recorded demonstrations must match."""
        return {key: value for key, value in self.to_dict().items() if key not in FILE_FIELDS}

    def expert(self) -> StatePolicy | None:
        """The demonstrator: a planner that labels the states of a running batch (demonstrations, DAgger labels);
        None if there is none."""
        return None

    def planner(self) -> StatePolicy | None:
        """The world's best planner, the expert reference line of reports. The same as `expert()` unless the
        world's demonstrator is imperfect (a GridNav world with a blind or noisy demonstrator)."""
        return self.expert()

    def vector_state(self, envs: VectorEnv) -> Any:
        """What the expert reads of a running `vector_env` (so it can label the states a learner is in)."""
        return list(getattr(envs, "envs"))

    def require_expert(self, purpose: str) -> StatePolicy:
        """The expert, or a `WorldError` saying that `purpose` needs one."""
        expert = self.expert()
        if expert is None:
            hint = "" if self.demonstrations is not None else " (give demonstrations from a file)"
            raise WorldError(f"world {self.name} has no expert: {purpose} needs one{hint}")
        return expert

    def symmetries(self) -> Symmetries | None:
        """Transforms of observations and actions under which the rules do not change (data augmentation)."""
        return None

    def snapshot(self, batch: EpisodeBatch) -> Any:
        """A copy of `batch`'s state that `restore` puts back (counterfactual rollouts); None: not supported."""
        return None

    def restore(self, batch: EpisodeBatch, snapshot: Any) -> None:
        raise WorldError(f"world {self.name} cannot restore a batch's state")

    def save_envs(self, batch: EpisodeBatch, rows: np.ndarray) -> list[Any]:
        """A copy of the state of each env `rows` of a running batch, one item per row, for `branch`."""
        raise WorldError(f"world {self.name} cannot copy a running episode (counterfactual rollouts need it)")

    def branch(self, saved: Sequence[Any], reseed: np.ndarray) -> EpisodeBatch:
        """A batch whose env j continues the episode saved in `saved[j]` (items may repeat). Its randomness from
        here on is drawn afresh from `reseed[j]`: two envs with the same saved state and the same reseed see the
        same future (common random numbers); reseed 0 keeps the episode's own future."""
        raise WorldError(f"world {self.name} cannot continue a saved episode (counterfactual rollouts need it)")

    def frame(self, batch: EpisodeBatch, index: int) -> np.ndarray | None:
        """An RGB picture of env `index` of a batch (for GIFs); None if the world cannot draw."""
        return None

    def check(self) -> None:
        """Raise a `WorldError`/`ValueError` now if the world cannot make an episode."""
        self.episodes(self.seeds.test(1))

    @property
    def n_actions(self) -> int:
        return int(self.action_space.n)

    @property
    def observation_shape(self) -> tuple[int, ...]:
        return tuple(self.observation_space.shape)

    @property
    def observation_dtype(self) -> np.dtype:
        return np.dtype(self.observation_space.dtype)

    @property
    def observation_bytes(self) -> int:
        """Bytes of one observation."""
        return int(np.prod(self.observation_shape)) * self.observation_dtype.itemsize

    @property
    def episode_bytes(self) -> int:
        """Bytes one running episode of a batch holds, for memory estimates (`rilnav.memory`): here its
        observations and a Python env's state (taken as 4 KiB); worlds that know better say so."""
        return 2 * self.observation_bytes + 4096

    def describe(self) -> str:
        return self.name

    @property
    def observation_name(self) -> str:
        """How messages name this world's observations."""
        return "observations"

    def __eq__(self, other: object) -> bool:
        return isinstance(other, World) and self.to_dict() == other.to_dict()

    def __hash__(self) -> int:
        return hash(repr(sorted(self.to_dict().items())))
