"""Demonstrations in the Farama format: export to and import from Minari 0.5.x datasets (optional import).

`export_minari(demos, "rilnav/expert-v0")` writes a dataset in Minari's datasets folder (`MINARI_DATASETS_PATH`,
else `~/.minari/datasets`), in Minari's HDF5 storage, lossless, one Minari episode per demonstration episode:

- `observations`: T + 1 rows (each step's observation, then the final one); `actions`, `rewards`: T rows;
- `terminations`: True at the last step of an episode that reached the goal, or collided in a world where a
  collision ends the episode; `truncations`: True at the last step of every other episode;
- per-episode metadata: `seed` (the map seed) and `options/episode` (the episode under that seed), so that
  `env.reset(seed=seed, options=options)` replays the map; and rilnav's outcome, `success` and `collision`;
- dataset metadata: the env spec of `rilnav/GridNav-v0` whose kwargs are the world's config fields (so that
  `dataset.recover_environment()` builds that world), and a `rilnav` entry with the attempt counts.

`import_minari(id_or_path)` reads such a dataset back (equal to what was exported), or one recorded in
`rilnav/GridNav-v0` by Minari's own `DataCollector` (outcome from its step infos, else from the rewards).

What is specific to the rilnav world is in `_env_spec_of_world` and `_world_of_env_spec`.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import inspect
import shutil
import warnings
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np

from rilnav import worlds
from rilnav.demos import FORMAT_NAME, FORMAT_VERSION, Demonstrations, DemosError
from rilnav.env import spaces
from rilnav.env.config import GridNavConfig, config_from_kwargs
from rilnav.env.registration import ENV_ID, register_envs

_ENTRY_POINT = "rilnav.env.gym_env:GridNavEnv"
_INSTALL = "pip install 'rilnav[minari]'"
_METADATA_KEY = "rilnav"
_NAGS = r"`(code_permalink|author|author_email|algorithm_name|description|eval_env)` is set to None"


# -- the world: the only rilnav-specific part ------------------------------------------------------------


def _env_spec_of_world(config: GridNavConfig) -> gymnasium.envs.registration.EnvSpec:
    """The Gymnasium env spec that builds `config`'s world: `rilnav/GridNav-v0` with the config's fields as
    kwargs (plain JSON values, as Minari stores the spec as JSON; `GridNavEnv` takes them as keywords)."""
    register_envs()
    return dataclasses.replace(gymnasium.spec(ENV_ID), kwargs=config.to_dict())


def _world_of_env_spec(env_spec: Any, what: str) -> tuple[GridNavConfig, gymnasium.Space]:
    """The world (config) a dataset's env spec builds, and the observation space its data must have;
    `DemosError` when the env is not rilnav's or its kwargs are no valid world."""
    if env_spec is None:
        raise DemosError(f"{what} has no env spec: it does not say which environment recorded it")
    if env_spec.id != ENV_ID and env_spec.entry_point != _ENTRY_POINT:
        raise DemosError(f"{what} was recorded in env {env_spec.id!r}, not rilnav's {ENV_ID}")
    kwargs = dict(env_spec.kwargs or {})
    kwargs.pop("render_mode", None)
    nested = kwargs.pop("config", None)  # a GridNavConfig, or the mapping the spec's JSON made of it
    if nested is not None and not isinstance(nested, (dict, GridNavConfig)):
        raise DemosError(f"{what}: its env kwargs hold a config of type {type(nested).__name__}, not a mapping")
    try:
        config = config_from_kwargs(nested, kwargs)
    except (ValueError, TypeError) as error:
        raise DemosError(f"{what}: its env kwargs are not a valid rilnav world: {_one_line(error)}") from None
    return config, spaces.observation_space(config)


# -- export ----------------------------------------------------------------------------------------------


def export_minari(demos: Demonstrations, dataset_id: str, *, author: str | None = None,
                  description: str | None = None) -> Any:
    """Write `demos` as the Minari dataset `dataset_id` (`(namespace/)name-vN`) in Minari's datasets folder
    and return it (a `minari.MinariDataset`). An existing id is refused; a failed export leaves nothing."""
    minari = _require_minari(storage=True)
    from minari.dataset.minari_dataset import parse_dataset_id  # optional dependency: rilnav[minari]
    from minari.storage import get_dataset_path  # optional dependency: rilnav[minari]

    if not isinstance(demos, Demonstrations):
        raise DemosError(f"export_minari needs Demonstrations, got {type(demos).__name__}")
    if demos.n_episodes == 0:
        raise DemosError("nothing to export: the demonstrations hold no episode")
    try:
        parse_dataset_id(dataset_id)
    except (ValueError, TypeError):  # Minari 0.5.4 fails on a missing version with a TypeError
        raise DemosError(f"dataset id {dataset_id!r} is malformed: Minari ids look like (namespace/)name-vN, "
                         "e.g. rilnav/expert-v0") from None
    target = get_dataset_path(dataset_id)
    if target.exists():
        raise DemosError(f"a Minari dataset {dataset_id!r} already exists at {target}: choose another id or "
                         f"delete it (minari delete {dataset_id})")
    grid = demos.config.config if isinstance(demos.config, worlds.GridNavWorld) else demos.config
    if not isinstance(grid, GridNavConfig):  # the env spec and the outcome reading are rilnav/GridNav-v0's
        raise DemosError(f"Minari export takes demonstrations of a GridNav world; these were recorded in "
                         f"{demos.world.describe()}")
    env_spec = _env_spec_of_world(grid)  # the world's rules: its demonstrator (blind, noisy) is not part of the env
    try:
        env_spec.to_json()  # a spec Minari cannot store would only warn, and lose recover_environment()
    except TypeError as error:
        raise DemosError(f"the world's env spec cannot be stored as JSON: {_one_line(error)}") from None

    created = _first_missing(get_dataset_path(), target)
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=_NAGS, category=UserWarning)
            dataset = minari.create_dataset_from_buffers(
                dataset_id, _episode_buffers(demos), env=env_spec, author=author, description=description,
                data_format="hdf5", **_lossless(minari.create_dataset_from_buffers),
            )
        dataset.storage.update_episode_metadata(
            [{"success": bool(s), "collision": bool(c)}
             for s, c in zip(demos.episode_success, demos.episode_collision)],
            episode_indices=range(demos.n_episodes),
        )
        dataset.storage.update_metadata({_METADATA_KEY: {
            "format": FORMAT_NAME, "version": FORMAT_VERSION, "episodes": demos.n_episodes,
            "attempts": demos.attempts, "attempt_successes": demos.attempt_successes,
            "attempt_collisions": demos.attempt_collisions,
        }})
    except BaseException:
        if created is not None:
            shutil.rmtree(created, ignore_errors=True)
        raise
    return dataset


def _episode_buffers(demos: Demonstrations) -> list[Any]:
    from minari.data_collector import EpisodeBuffer  # optional dependency: rilnav[minari]

    terminated = demos.episode_terminated()
    buffers = []
    for e, (start, length) in enumerate(zip(demos.episode_starts, demos.episode_lengths)):
        rows = slice(int(start), int(start + length))
        end = np.zeros(int(length), dtype=np.bool_)
        end[-1] = True
        buffers.append(EpisodeBuffer(
            seed=int(demos.map_seeds[e]), options={"episode": int(demos.map_episodes[e])},
            observations=np.concatenate([demos.observations[rows], demos.final_observations[e:e + 1]]),
            actions=demos.actions[rows].copy(), rewards=demos.rewards[rows].copy(),
            terminations=end & terminated[e], truncations=end & ~terminated[e],
            infos={},  # an empty group: Minari 0.5.4's EpisodeData repr fails on episodes without infos
        ))
    return buffers


def _lossless(create: Any) -> dict[str, Any]:
    """`jpeg_encoding=False` where this Minari has it (0.5.4 JPEG-encodes large uint8 0..255 image spaces)."""
    return {"jpeg_encoding": False} if "jpeg_encoding" in inspect.signature(create).parameters else {}


def _first_missing(root: Path, target: Path) -> Path | None:
    """The outermost folder from `root` down to `target` that does not exist yet: what an export creates
    (the dataset's folder, and those of any new namespace)."""
    path = Path(root)
    for part in Path(target).relative_to(root).parts:
        path = path / part
        if not path.exists():
            return path
    return None


# -- import ----------------------------------------------------------------------------------------------


def import_minari(dataset_id_or_path: str) -> Demonstrations:
    """The demonstrations of a Minari dataset: an id in Minari's datasets folder, or the path of a dataset
    folder. A dataset of another env, or whose spaces or data do not fit the world, raises `DemosError`."""
    minari = _require_minari(storage=False)
    what = f"Minari dataset {dataset_id_or_path!r}"
    dataset = _open(minari, str(dataset_id_or_path), what)
    config, obs_space = _world_of_env_spec(dataset.env_spec, what)
    if not _same_space(dataset.observation_space, obs_space):
        raise DemosError(f"{what}: its observation space {_one_line(dataset.observation_space)} does not match "
                         f"the world's {_one_line(obs_space)} (obs_mode {config.obs_mode!r})")
    if dataset.action_space != spaces.action_space():
        raise DemosError(f"{what}: its action space {_one_line(dataset.action_space)} is not "
                         f"{spaces.action_space()}")
    try:
        indices = dataset.episode_indices
        episodes = list(dataset.iterate_episodes())
        metadatas = list(dataset.storage.get_episode_metadata(indices))
        stored = dataset.storage.metadata.get(_METADATA_KEY)
    except ImportError:
        raise _storage_missing() from None
    except (ValueError, KeyError, TypeError, AssertionError, OSError) as error:
        raise DemosError(f"{what}: cannot read its episodes: {_one_line(error)}") from None
    if not episodes:
        raise DemosError(f"{what} holds no episode")

    observations, actions, rewards, finals, success, collision, lengths = [], [], [], [], [], [], []
    for number, (episode, metadata) in enumerate(zip(episodes, metadatas)):
        obs, acts = episode.observations, episode.actions
        if not isinstance(obs, np.ndarray) or not isinstance(acts, np.ndarray):
            raise DemosError(f"{what}: episode {number} has structured observations or actions, not arrays")
        rews = np.asarray(episode.rewards, dtype=np.float64).reshape(-1)
        steps = len(rews)
        if steps == 0 or len(obs) != steps + 1 or acts.size != steps:
            raise DemosError(f"{what}: episode {number} has {len(obs)} observations, {acts.size} actions and "
                             f"{steps} rewards: expected T + 1, T and T with T >= 1")
        observations.append(obs[:-1])
        finals.append(obs[-1:])
        actions.append(acts.reshape(steps))
        rewards.append(rews)
        lengths.append(steps)
        won, hit = _outcome(episode, metadata, rews, config)
        success.append(won)
        collision.append(hit and not (won and config.collision_ends_episode))

    seeds, map_episodes = _maps(metadatas)
    counts = {}
    if isinstance(stored, dict) and stored.get("episodes") == len(episodes):
        counts = {name: stored[name] for name in ("attempts", "attempt_successes", "attempt_collisions")
                  if name in stored}
    try:
        return Demonstrations(
            observations=np.concatenate(observations), actions=np.concatenate(actions),
            rewards=np.concatenate(rewards), episode_starts=np.cumsum([0, *lengths[:-1]]),
            final_observations=np.concatenate(finals), episode_success=np.array(success, dtype=np.bool_),
            episode_collision=np.array(collision, dtype=np.bool_), map_seeds=seeds, map_episodes=map_episodes,
            config=config, **counts,
        )
    except DemosError as error:
        raise DemosError(f"{what}: {error}") from None


def _open(minari: Any, name: str, what: str) -> Any:
    """The dataset at a folder path (the dataset's folder or its `data` folder), else by id."""
    path = Path(name)
    try:
        for folder in (path / "data", path):
            if (folder / "metadata.json").is_file():
                return minari.MinariDataset(folder)
        try:
            return minari.load_dataset(name)
        except FileNotFoundError:
            from minari.storage import get_dataset_path  # optional dependency: rilnav[minari]

            raise DemosError(f"{what} not found: no such id in {get_dataset_path()} (MINARI_DATASETS_PATH) and "
                             "no dataset folder at that path") from None
    except ImportError:
        raise _storage_missing() from None
    except (ValueError, KeyError, TypeError, AssertionError, OSError) as error:
        if isinstance(error, DemosError):
            raise
        raise DemosError(f"{what} cannot be read: {_one_line(error)}") from None


def _outcome(episode: Any, metadata: dict, rewards: np.ndarray, config: GridNavConfig) -> tuple[bool, bool]:
    """(success, collision) of an episode: from the metadata rilnav's export stores, else from the env's step
    infos (Minari's DataCollector keeps them), else from the rewards as `rilnav.demos.from_trajectories`."""
    if "success" in metadata:
        return bool(metadata["success"]), bool(metadata.get("collision", False))
    infos = episode.infos or {}
    if "success" in infos and len(infos["success"]):
        hit = bool(np.any(np.asarray(infos["collision"])[1:])) if "collision" in infos else False
        return bool(np.asarray(infos["success"])[-1]), hit
    terminal = bool(np.asarray(episode.terminations)[-1])
    won = terminal and float(rewards[-1]) > config.reward_step + 0.5 * config.reward_goal
    if config.collision_ends_episode:
        return won, terminal and not won
    hit = config.reward_collision != 0 and bool(np.isclose(rewards, config.reward_step + config.reward_collision).any())
    return won, hit


def _maps(metadatas: list[dict]) -> tuple[np.ndarray, np.ndarray]:
    """(map_seeds, map_episodes): the episodes' reset seeds and `options["episode"]` when every episode has a
    seed, else 0..E-1 (and episode 0 of each)."""
    e = len(metadatas)
    if not all(metadata.get("seed") is not None for metadata in metadatas):
        return np.arange(e, dtype=np.uint64), np.zeros(e, dtype=np.int64)
    seeds = np.array([int(metadata["seed"]) for metadata in metadatas], dtype=np.uint64)
    episodes = []
    for metadata in metadatas:
        options = metadata.get("options")
        episode = options.get("episode", 0) if isinstance(options, dict) else 0
        episodes.append(int(episode))
    return seeds, np.array(episodes, dtype=np.int64)


def _same_space(stored: Any, expected: gymnasium.spaces.Box) -> bool:
    return (isinstance(stored, gymnasium.spaces.Box) and stored.shape == expected.shape
            and stored.dtype == expected.dtype and np.array_equal(stored.low, expected.low)
            and np.array_equal(stored.high, expected.high))


# -- the optional dependency -----------------------------------------------------------------------------


def _require_minari(storage: bool) -> Any:
    """The `minari` module; with `storage`, also its HDF5 storage (h5py), which an export writes."""
    try:
        import minari  # optional dependency: rilnav[minari]
    except ImportError:
        raise DemosError(f"Minari datasets: this needs the minari package: {_INSTALL}") from None
    if storage and importlib.util.find_spec("h5py") is None:
        raise _storage_missing()
    return minari


def _storage_missing() -> DemosError:
    return DemosError(f"Minari datasets: this needs the minari package with its HDF5 storage (h5py): {_INSTALL}")


def _one_line(value: Any) -> str:
    return " ".join(str(value).split())
