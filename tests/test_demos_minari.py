"""Demonstrations to and from Minari datasets (Farama's offline-RL format); skipped without minari and h5py."""

import dataclasses

import numpy as np
import pytest

minari = pytest.importorskip("minari")
pytest.importorskip("h5py")  # Minari's HDF5 storage, which the export writes

from rilnav.demos import Demonstrations  # noqa: E402
from rilnav.demos_minari import _env_spec_of_world, export_minari, import_minari  # noqa: E402
from rilnav.env import spaces  # noqa: E402
from rilnav.env.config import GridNavConfig  # noqa: E402

try:
    from rilnav.expert.collect import collect_demonstrations
except ImportError:  # before the move out of rilnav.expert
    from rilnav.expert.collect import collect_demonstrations

ARRAYS = ("observations", "actions", "rewards", "episode_starts", "final_observations", "episode_success",
          "episode_collision", "map_seeds", "map_episodes")
pytestmark = pytest.mark.filterwarnings("ignore:.*is set to None:UserWarning")
WORLDS = {"grid": GridNavConfig(), "egocentric": GridNavConfig(obs_mode="egocentric")}


@pytest.fixture(autouse=True)
def datasets_folder(tmp_path, monkeypatch):
    folder = tmp_path / "minari"
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(folder))
    return folder


@pytest.fixture(scope="module", params=sorted(WORLDS))
def demos(request):
    return collect_demonstrations(WORLDS[request.param], 20, seed=0)


@pytest.fixture(scope="module")
def rough_demos():
    """Failures kept (truncated at 6 steps), collisions marked in a world where they do not end the episode,
    and map seeds beyond int64."""
    config = GridNavConfig(max_steps=6, collision_ends_episode=False)
    demos = collect_demonstrations(config, 12, seed=1, include_failures=True)
    fields = {name: getattr(demos, name) for name in ARRAYS}
    fields["episode_collision"] = np.arange(demos.n_episodes) % 3 == 0
    fields["map_seeds"] = np.uint64(2**64 - 1) - np.arange(demos.n_episodes, dtype=np.uint64)
    fields["map_episodes"] = np.arange(demos.n_episodes) % 2
    return Demonstrations(**fields, config=config, attempts=demos.n_episodes + 3,
                          attempt_successes=int(demos.episode_success.sum()),
                          attempt_collisions=int(fields["episode_collision"].sum()) + 1)


def assert_same(a, b):
    for name in ARRAYS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and np.array_equal(x, y), name
    assert a.config == b.config
    assert (a.attempts, a.attempt_successes, a.attempt_collisions) == \
        (b.attempts, b.attempt_successes, b.attempt_collisions)


def test_minari_reads_the_export(demos, datasets_folder):
    export_minari(demos, "rilnav/expert-v0", author="tests", description="expert demonstrations")
    assert (datasets_folder / "rilnav" / "expert-v0" / "data" / "metadata.json").is_file()
    dataset = minari.load_dataset("rilnav/expert-v0")
    assert dataset.total_episodes == demos.n_episodes
    assert dataset.total_steps == demos.n_transitions
    assert dataset.observation_space == spaces.observation_space(demos.config)
    assert dataset.action_space == spaces.action_space()
    terminated = demos.episode_terminated()
    metadata = list(dataset.storage.get_episode_metadata(range(demos.n_episodes)))
    for e, episode in enumerate(dataset.iterate_episodes()):
        start, length = demos.episode_starts[e], demos.episode_lengths[e]
        assert len(episode) == length
        assert np.array_equal(episode.observations[:-1], demos.observations[start:start + length])
        assert np.array_equal(episode.observations[-1], demos.final_observations[e])
        assert np.array_equal(episode.actions, demos.actions[start:start + length])
        assert np.array_equal(episode.rewards, demos.rewards[start:start + length])
        assert episode.terminations[-1] == terminated[e] and episode.truncations[-1] == (not terminated[e])
        assert not episode.terminations[:-1].any() and not episode.truncations[:-1].any()
        assert metadata[e]["seed"] == demos.map_seeds[e]
        assert metadata[e]["options"]["episode"] == demos.map_episodes[e]
        repr(episode)


def test_recovered_environment_replays_the_maps(demos):
    dataset = export_minari(demos, "expert-v0")
    env = dataset.recover_environment()
    try:
        assert env.observation_space == dataset.observation_space
        assert env.unwrapped.config == demos.config
        metadata = list(dataset.storage.get_episode_metadata(range(3)))
        for e, episode in enumerate(dataset.iterate_episodes(range(3))):
            obs, _ = env.reset(seed=metadata[e]["seed"], options=metadata[e]["options"])
            assert np.array_equal(obs, episode.observations[0])
            obs, reward, *_ = env.step(int(episode.actions[0]))
            assert obs in env.observation_space and reward == episode.rewards[0]
    finally:
        env.close()


def test_round_trip(demos):
    export_minari(demos, "expert-v1")
    assert_same(import_minari("expert-v1"), demos)


def test_round_trip_failures_collisions_and_large_seeds(rough_demos, datasets_folder):
    assert not rough_demos.episode_success.all() and rough_demos.episode_collision.any()
    export_minari(rough_demos, "rough-v0")
    assert_same(import_minari("rough-v0"), rough_demos)
    assert_same(import_minari(str(datasets_folder / "rough-v0")), rough_demos)  # by path


def test_an_existing_or_malformed_id_is_refused(demos, datasets_folder):
    export_minari(demos, "taken-v0")
    before = sorted(p.relative_to(datasets_folder) for p in datasets_folder.rglob("*"))
    with pytest.raises(ValueError, match="already exists"):
        export_minari(demos, "taken-v0")
    with pytest.raises(ValueError, match="malformed"):
        export_minari(demos, "no-version")
    assert sorted(p.relative_to(datasets_folder) for p in datasets_folder.rglob("*")) == before


def test_a_failed_export_leaves_nothing(demos, datasets_folder, monkeypatch):
    from minari.dataset._storages.hdf5_storage import HDF5Storage

    def fail(self, episodes):
        raise OSError("disk full")

    monkeypatch.setattr(HDF5Storage, "update_episodes", fail)
    with pytest.raises(OSError, match="disk full"):
        export_minari(demos, "new-space/broken-v0")
    assert not (datasets_folder / "new-space").exists()


def test_a_foreign_env_is_refused(datasets_folder):
    from minari.data_collector import EpisodeBuffer

    buffer = EpisodeBuffer(observations=np.zeros((3, 4), dtype=np.float32), actions=np.array([0, 1]),
                           rewards=np.ones(2), terminations=np.array([False, True]),
                           truncations=np.zeros(2, dtype=bool), infos={})
    minari.create_dataset_from_buffers("cartpole-v0", [buffer], env="CartPole-v1", algorithm_name="none")
    with pytest.raises(ValueError, match="'CartPole-v1', not rilnav's rilnav/GridNav-v0") as error:
        import_minari("cartpole-v0")
    assert "\n" not in str(error.value)
    with pytest.raises(ValueError, match="not found"):
        import_minari("missing-v0")


def test_a_mismatched_observation_space_is_refused():
    from minari.data_collector import EpisodeBuffer

    config = GridNavConfig()  # the env spec says grid, the data are egocentric vectors
    space = spaces.observation_space(dataclasses.replace(config, obs_mode="egocentric"))
    buffer = EpisodeBuffer(observations=np.zeros((2, *space.shape), dtype=np.float32), actions=np.array([0]),
                           rewards=np.ones(1), terminations=np.array([True]), truncations=np.array([False]),
                           infos={})
    minari.create_dataset_from_buffers("odd-v0", [buffer], env=_env_spec_of_world(config),
                                       observation_space=space, algorithm_name="none")
    with pytest.raises(ValueError, match="observation space .* does not match the world's"):
        import_minari("odd-v0")


def test_missing_minari_is_a_clear_error(demos, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "minari", None)
    with pytest.raises(ValueError, match=r"needs the minari package: pip install 'rilnav\[minari\]'"):
        export_minari(demos, "any-v0")
    with pytest.raises(ValueError, match="needs the minari package"):
        import_minari("any-v0")


def test_demonstrations_of_a_world_with_another_demonstrator_export_as_its_env(datasets_folder):
    from rilnav.worlds import catalog

    world = catalog.get("blind-demos").world
    blind = collect_demonstrations(world, 6, seed=0)
    assert blind.config is world  # the demonstrator is part of the world, not of its env
    export_minari(blind, "rilnav/blind-v0")
    back = import_minari("rilnav/blind-v0")
    assert back.config == world.config
    assert np.array_equal(back.observations, blind.observations) and np.array_equal(back.actions, blind.actions)


def test_demonstrations_of_a_gymnasium_world_are_refused_in_one_line():
    pytest.importorskip("minigrid")
    from rilnav.worlds import catalog

    demos = collect_demonstrations(catalog.get("minigrid-8x8").world, 2, seed=0)
    with pytest.raises(ValueError, match="takes demonstrations of a GridNav world; these were recorded in Dynamic-Obstacles 8x8"):
        export_minari(demos, "rilnav/minigrid-v0")


def test_a_dataset_whose_spec_holds_a_config_object_imports_and_recovers(datasets_folder):
    # gym.make(..., config=GridNavConfig(...)) stores the config in the spec; its JSON turns it into a mapping
    import gymnasium
    from minari.data_collector import EpisodeBuffer

    config = GridNavConfig(obs_mode="egocentric", n_agents=2)
    demos = collect_demonstrations(config, 3, seed=0)
    env = gymnasium.make("rilnav/GridNav-v0", config=config)
    starts = np.append(demos.episode_starts, demos.n_transitions)
    buffers = []
    for episode, (first, end) in enumerate(zip(starts[:-1], starts[1:])):
        obs = np.concatenate([demos.observations[first:end], demos.final_observations[episode:episode + 1]])
        steps = end - first
        buffers.append(EpisodeBuffer(observations=obs, actions=demos.actions[first:end], rewards=demos.rewards[first:end],
                                     terminations=np.arange(steps) == steps - 1, truncations=np.zeros(steps, bool),
                                     infos={}))
    minari.create_dataset_from_buffers("rilnav/nested-v0", buffers, env=env, algorithm_name="expert")
    assert import_minari("rilnav/nested-v0").config == config
    assert minari.load_dataset("rilnav/nested-v0").recover_environment().unwrapped.config == config
