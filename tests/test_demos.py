"""Demonstrations: the validated dataset, its versioned `.npz` file (and every way a file can be bad), the split
by episode, and expert collection (batch-size independent, replayable step by step in the core)."""

import dataclasses
import io
import json
import os
import struct
import zipfile

import numpy as np
import pytest

from rilnav.demos import Demonstrations, DemosError, concatenate, load, save
from rilnav.env import core
from rilnav.env.config import GridNavConfig
from rilnav.expert.collect import collect_demonstrations
from rilnav.expert.planner import ShortestPathPolicy
from rilnav.policy import RandomPolicy

ARRAYS = ("observations", "actions", "rewards", "episode_starts", "final_observations", "episode_success",
          "episode_collision", "map_seeds", "map_episodes")
DTYPES = {"actions": np.int64, "rewards": np.float64, "episode_starts": np.int64, "episode_success": np.bool_,
          "episode_collision": np.bool_, "map_seeds": np.uint64, "map_episodes": np.int64}
LAYOUT = "A..X.\n.X...\n..o.G"
CROWDED = GridNavConfig(n_agents=8)
"""A world where the plain shortest path (blind to the movers) often collides: failures to keep or drop."""


@pytest.fixture(scope="module")
def grid_demos():
    return collect_demonstrations(GridNavConfig(), 20)


@pytest.fixture(scope="module")
def ego_demos():
    return collect_demonstrations(GridNavConfig(obs_mode="egocentric"), 20)


@pytest.fixture(scope="module")
def layout_demos():
    return collect_demonstrations(GridNavConfig(layout=LAYOUT), 10, include_failures=True)


@pytest.fixture(scope="module")
def mixed_demos():
    """Successes and collisions kept, attempt counts above the kept successes."""
    return collect_demonstrations(CROWDED, 30, include_failures=True, policy=ShortestPathPolicy(CROWDED))


@pytest.fixture(scope="module")
def saved_file(grid_demos, tmp_path_factory):
    return save(grid_demos, tmp_path_factory.mktemp("saved") / "demos.npz")


def kwargs(demos, **changes):
    """The constructor arguments of `demos` (writable copies), with some changed."""
    values = {name: np.array(getattr(demos, name)) for name in ARRAYS}
    values.update(config=demos.config, attempts=demos.attempts, attempt_successes=demos.attempt_successes,
                  attempt_collisions=demos.attempt_collisions)
    values.update(changes)
    return values


def assert_same(a, b):
    for name in ARRAYS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and x.shape == y.shape and np.array_equal(x, y), name
    assert a.config == b.config and a.config.to_dict() == b.config.to_dict()
    assert (a.attempts, a.attempt_successes, a.attempt_collisions) == \
        (b.attempts, b.attempt_successes, b.attempt_collisions)
    assert a.obs_mode == b.obs_mode


def episode(demos, e):
    """(observations, actions, rewards, final observation) of episode e."""
    start, length = demos.episode_starts[e], demos.episode_lengths[e]
    rows = slice(start, start + length)
    return demos.observations[rows], demos.actions[rows], demos.rewards[rows], demos.final_observations[e]


def episodes_by_seed(demos):
    return {int(demos.map_seeds[e]): episode(demos, e) for e in range(demos.n_episodes)}


# -- the dataset -------------------------------------------------------------------------------------------


def test_demos_error_is_a_value_error():
    assert issubclass(DemosError, ValueError)


@pytest.mark.parametrize("fixture", ["grid_demos", "ego_demos"])
def test_shapes_and_dtypes_follow_the_field_docstrings(fixture, request):
    d = request.getfixturevalue(fixture)
    n, e = d.n_transitions, d.n_episodes
    assert e == 20 and n == len(d.actions) > e
    if d.obs_mode == "grid":
        assert d.observations.shape == (n, 4, 10, 10) and d.observations.dtype == np.uint8
        assert set(np.unique(d.observations)) <= {0, 1}
    else:
        assert d.observations.shape == (n, 3 * 5 * 5 + 2) and d.observations.dtype == np.float32
        assert np.all(np.abs(d.observations) <= 1.0)
    assert d.observations.shape[1:] == core.observation_shape(d.config)
    assert d.final_observations.shape == (e, *d.observations.shape[1:])
    assert d.final_observations.dtype == d.observations.dtype
    for name, dtype in DTYPES.items():
        array = getattr(d, name)
        assert array.dtype == dtype, name
        assert array.shape == ((n,) if name in ("actions", "rewards") else (e,)), name
    assert d.actions.min() >= 0 and d.actions.max() <= 3
    assert d.obs_mode == d.config.obs_mode


@pytest.mark.parametrize("fixture", ["grid_demos", "ego_demos"])
def test_arrays_are_read_only_and_the_dataset_is_frozen(fixture, request):
    d = request.getfixturevalue(fixture)
    for name in ARRAYS:
        array = getattr(d, name)
        assert not array.flags.writeable, name
        with pytest.raises(ValueError):
            array[0] = array[0]
    with pytest.raises(dataclasses.FrozenInstanceError):
        d.actions = np.zeros(3)


def test_the_dataset_copies_its_inputs(grid_demos):
    values = kwargs(grid_demos)
    d = Demonstrations(**values)
    values["actions"][:] = 0
    values["observations"][:] = 0
    assert np.array_equal(d.actions, grid_demos.actions) and np.array_equal(d.observations, grid_demos.observations)


def test_episode_lengths_index_and_summary(grid_demos):
    d = grid_demos
    lengths = d.episode_lengths
    assert lengths.shape == (20,) and (lengths >= 1).all() and lengths.sum() == d.n_transitions
    assert np.array_equal(lengths, np.diff(np.append(d.episode_starts, d.n_transitions)))
    index = d.episode_index()
    assert index.shape == (d.n_transitions,)
    assert np.array_equal(np.bincount(index, minlength=20), lengths)
    assert (np.diff(index) >= 0).all() and np.array_equal(index[d.episode_starts], np.arange(20))
    summary = d.summary()
    assert {"episodes", "transitions", "success_rate", "collision_rate", "mean_length"} <= set(summary)
    assert summary["episodes"] == 20 and summary["transitions"] == d.n_transitions
    assert summary["success_rate"] == 1.0 and summary["collision_rate"] == 0.0
    assert summary["mean_length"] == pytest.approx(d.n_transitions / 20)
    json.dumps(summary)  # plain values, printable as JSON


def test_attempt_counts_default_to_the_kept_episodes(mixed_demos):
    values = kwargs(mixed_demos, attempts=-1, attempt_successes=-1, attempt_collisions=-1)
    d = Demonstrations(**values)
    assert d.attempts == d.n_episodes
    assert d.attempt_successes == int(d.episode_success.sum()) and d.attempt_collisions == int(
        d.episode_collision.sum())
    assert 0 < d.attempt_successes < d.n_episodes and d.attempt_collisions > 0


# Each inconsistency: (changes to a valid dataset's arguments, a pattern the message must match).
def _bad_cases(d):
    n, e = d.n_transitions, d.n_episodes
    starts = np.array(d.episode_starts)
    swapped = starts.copy()
    swapped[[1, 2]] = swapped[[2, 1]]
    repeated = starts.copy()
    repeated[2] = repeated[1]
    past = starts.copy()
    past[-1] = n
    actions_high, actions_low = np.array(d.actions), np.array(d.actions)
    actions_high[3], actions_low[0] = 4, -1
    nan_rewards, inf_rewards = np.array(d.rewards), np.array(d.rewards)
    nan_rewards[1], inf_rewards[-1] = np.nan, -np.inf
    both = np.array(d.episode_success)
    both[0] = True
    collided = np.zeros(e, dtype=bool)
    collided[0] = True
    ego = GridNavConfig(obs_mode="egocentric")
    return {
        "obs-shape-for-mode": (dict(config=ego), r"observations have shape .*egocentric"),
        "obs-count": (dict(observations=np.array(d.observations[:-1])), r"observations have shape"),
        "obs-grid-size": (dict(config=GridNavConfig(height=9)), r"observations have shape"),
        "action-4": (dict(actions=actions_high), r"actions must be in 0\.\.3"),
        "action-negative": (dict(actions=actions_low), r"actions must be in 0\.\.3"),
        "rewards-short": (dict(rewards=np.array(d.rewards[:-1])), r"rewards must both have shape"),
        "rewards-nan": (dict(rewards=nan_rewards), r"rewards must be finite"),
        "rewards-inf": (dict(rewards=inf_rewards), r"rewards must be finite"),
        "starts-not-at-0": (dict(episode_starts=starts + 1), r"episode_starts must start at 0"),
        "starts-not-increasing": (dict(episode_starts=swapped), r"episode_starts must .*increase strictly"),
        "starts-repeated": (dict(episode_starts=repeated), r"episode_starts must .*increase strictly"),
        "starts-past-the-end": (dict(episode_starts=past), r"episode_starts must .*stay below"),
        "no-boundaries": (dict(episode_starts=np.zeros(0, dtype=np.int64)), r"no episode boundaries"),
        "final-count": (dict(final_observations=np.array(d.final_observations[:-1])), r"final_observations have"),
        "success-length": (dict(episode_success=np.array(d.episode_success[:-1])), r"episode_success has shape"),
        "collision-length": (dict(episode_collision=np.zeros(e + 1, dtype=bool)), r"episode_collision has shape"),
        "seeds-length": (dict(map_seeds=np.array(d.map_seeds[:-1])), r"map_seeds has shape"),
        "map-episodes-length": (dict(map_episodes=np.zeros(e - 1, dtype=np.int64)), r"map_episodes has shape"),
        "success-and-collision": (dict(episode_success=both, episode_collision=collided),
                                  r"cannot both succeed and collide"),
        "attempts-fewer": (dict(attempts=e - 1), r"attempts=\d+ is fewer than the \d+ kept"),
        "attempt-successes-fewer": (dict(attempt_successes=int(d.episode_success.sum()) - 1),
                                    r"attempt_successes=\d+ is fewer than"),
        "attempt-collisions-fewer": (dict(episode_success=np.zeros(e, dtype=bool), episode_collision=collided,
                                          attempt_successes=0, attempt_collisions=0),
                                     r"attempt_collisions=0 is fewer than the 1 kept"),
        "attempt-successes-above-attempts": (dict(attempts=e, attempt_successes=e + 1), r"cannot exceed attempts"),
        "attempts-not-integer": (dict(attempts=20.0), r"attempts=20\.0 must be an integer"),
        "attempts-bool": (dict(attempts=True), r"attempts=True must be an integer"),
        "config-type": (dict(config=GridNavConfig().to_dict()), r"config must be a GridNavConfig"),
    }


_CASES = ("obs-shape-for-mode", "obs-count", "obs-grid-size", "action-4", "action-negative", "rewards-short",
          "rewards-nan", "rewards-inf", "starts-not-at-0", "starts-not-increasing", "starts-repeated",
          "starts-past-the-end", "no-boundaries", "final-count", "success-length", "collision-length",
          "seeds-length", "map-episodes-length", "success-and-collision", "attempts-fewer",
          "attempt-successes-fewer", "attempt-collisions-fewer", "attempt-successes-above-attempts",
          "attempts-not-integer", "attempts-bool", "config-type")


def test_the_case_list_is_complete(grid_demos):
    assert set(_bad_cases(grid_demos)) == set(_CASES)


@pytest.mark.parametrize("case", _CASES)
def test_each_inconsistency_is_a_demos_error_naming_it(case, grid_demos):
    changes, pattern = _bad_cases(grid_demos)[case]
    with pytest.raises(DemosError, match=pattern):
        Demonstrations(**kwargs(grid_demos, **changes))


def test_success_after_a_collision_is_valid_where_collisions_do_not_end_the_episode(grid_demos, tmp_path):
    d = grid_demos
    both = np.zeros(d.n_episodes, dtype=bool)
    both[0] = True
    goes_on = d.config.replace(collision_ends_episode=False)
    data = Demonstrations(**kwargs(d, config=goes_on, episode_success=np.ones(d.n_episodes, dtype=bool),
                                   episode_collision=both, attempts=-1, attempt_successes=-1,
                                   attempt_collisions=-1))
    assert data.summary()["collision_rate"] == 1 / d.n_episodes and data.summary()["success_rate"] == 1.0
    assert data.episode_terminated().all()  # every episode reached the goal
    back = load(save(data, tmp_path / "goes_on.npz"))
    assert back.episode_collision.tolist() == both.tolist() and back.config == goes_on


def test_the_expert_records_collided_then_successful_episodes():
    config = GridNavConfig(n_agents=8, collision_ends_episode=False)  # crowded: the expert sometimes collides
    d = collect_demonstrations(config, 300, seed=0)
    assert d.episode_success.all() and d.episode_collision.any()
    assert d.attempt_collisions >= int(d.episode_collision.sum())


def test_an_empty_dataset_is_consistent(grid_demos):
    empty = grid_demos.select_episodes([])
    assert empty.n_episodes == 0 and empty.n_transitions == 0
    assert empty.observations.shape == (0, 4, 10, 10) and empty.final_observations.shape == (0, 4, 10, 10)
    summary = empty.summary()
    assert summary["episodes"] == 0 and np.isnan(summary["success_rate"]) and np.isnan(summary["mean_length"])


# -- select, split, concatenate ----------------------------------------------------------------------------


def test_select_episodes_keeps_the_given_episodes_in_order(mixed_demos):
    d = mixed_demos
    chosen = [5, 0, 17, 3]
    sub = d.select_episodes(chosen)
    assert sub.n_episodes == 4 and sub.n_transitions == d.episode_lengths[chosen].sum()
    for new, old in enumerate(chosen):
        for x, y in zip(episode(sub, new), episode(d, old)):
            assert np.array_equal(x, y)
        for name in ("episode_success", "episode_collision", "map_seeds", "map_episodes"):
            assert getattr(sub, name)[new] == getattr(d, name)[old]
    assert sub.attempts == 4 and sub.attempt_successes == int(sub.episode_success.sum())
    assert sub.attempt_collisions == int(sub.episode_collision.sum()) and sub.config == d.config
    assert not sub.observations.flags.writeable


def test_split_is_by_whole_disjoint_episodes_covering_everything(mixed_demos):
    d = mixed_demos
    train, validation = d.split(0.2, seed=3)
    assert (train.n_episodes, validation.n_episodes) == (24, 6)
    assert train.n_transitions + validation.n_transitions == d.n_transitions
    original = episodes_by_seed(d)
    assert len(original) == d.n_episodes  # map seeds identify episodes here
    train_seeds, validation_seeds = set(episodes_by_seed(train)), set(episodes_by_seed(validation))
    assert not train_seeds & validation_seeds and train_seeds | validation_seeds == set(original)
    for part in (train, validation):
        for seed, parts in episodes_by_seed(part).items():
            assert all(np.array_equal(x, y) for x, y in zip(parts, original[seed]))
        assert part.config == d.config


def test_split_is_deterministic_per_seed(grid_demos):
    first = grid_demos.split(0.25, seed=7)
    again = grid_demos.split(0.25, seed=7)
    for a, b in zip(first, again):
        assert_same(a, b)
    others = [set(grid_demos.split(0.25, seed=s)[1].map_seeds.tolist()) for s in range(5)]
    assert len({frozenset(o) for o in others}) > 1  # the seed matters


@pytest.mark.parametrize("fraction", [0.0, 1.0, -0.1, 1.5, float("nan")])
def test_split_rejects_bad_fractions(grid_demos, fraction):
    with pytest.raises(ValueError, match="validation_fraction"):
        grid_demos.split(fraction)


def test_split_keeps_at_least_one_episode_on_each_side(grid_demos):
    for fraction in (0.001, 0.999):
        train, validation = grid_demos.split(fraction)
        assert train.n_episodes >= 1 and validation.n_episodes >= 1
        assert train.n_episodes + validation.n_episodes == 20


@pytest.mark.parametrize("episodes", [[], [4]])
def test_split_needs_two_episodes(grid_demos, episodes):
    with pytest.raises(ValueError, match="cannot split"):
        grid_demos.select_episodes(episodes).split()


def test_concatenate_joins_consistently_and_adds_attempts(mixed_demos):
    d = mixed_demos
    a, b = d.select_episodes(range(0, 12)), d.select_episodes(range(12, 30))
    joined = concatenate([a, b])
    for name in ARRAYS:
        assert np.array_equal(getattr(joined, name), getattr(d, name)), name
    assert joined.attempts == a.attempts + b.attempts == 30
    assert joined.attempt_successes == int(d.episode_success.sum())
    full = concatenate([d, d])
    assert full.n_episodes == 60 and full.attempts == 2 * d.attempts
    assert full.attempt_collisions == 2 * d.attempt_collisions
    assert np.array_equal(full.episode_starts[30:], d.episode_starts + d.n_transitions)
    assert_same(concatenate([d]), d)


def test_concatenate_rejects_different_worlds_and_nothing(grid_demos, ego_demos):
    with pytest.raises(DemosError, match="different worlds"):
        concatenate([grid_demos, ego_demos])
    other = collect_demonstrations(GridNavConfig(reward_step=-0.02), 2)
    with pytest.raises(DemosError, match="configs differ"):
        concatenate([grid_demos, other])
    with pytest.raises(DemosError, match="nothing to concatenate"):
        concatenate([])


# -- the file: round trips and atomic writes ---------------------------------------------------------------


@pytest.mark.parametrize("fixture", ["grid_demos", "ego_demos", "layout_demos", "mixed_demos"])
def test_save_load_round_trip(fixture, request, tmp_path):
    d = request.getfixturevalue(fixture)
    path = save(d, tmp_path / "demos.npz")
    assert path == tmp_path / "demos.npz" and path.is_file()
    loaded = load(path)
    assert_same(loaded, d)
    assert all(not getattr(loaded, name).flags.writeable for name in ARRAYS)
    if fixture == "layout_demos":
        assert loaded.config.layout == LAYOUT and loaded.config.parsed_layout == d.config.parsed_layout
    assert load(str(path)).n_episodes == d.n_episodes  # a str path works too
    assert [p.name for p in tmp_path.iterdir()] == ["demos.npz"]  # no temporary left behind


def test_saving_replaces_an_existing_file(grid_demos, ego_demos, tmp_path):
    path = tmp_path / "demos.npz"
    save(grid_demos, path)
    save(ego_demos, path)
    assert_same(load(path), ego_demos)
    assert [p.name for p in tmp_path.iterdir()] == ["demos.npz"]


def test_a_failed_save_leaves_the_existing_file_untouched(grid_demos, ego_demos, tmp_path, monkeypatch):
    path = save(grid_demos, tmp_path / "demos.npz")
    before = path.read_bytes()

    def half_write(file, *args, **kwargs):
        file.write(b"PK\x03\x04 half a zip")
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez_compressed", half_write)
    with pytest.raises(OSError, match="disk full"):
        save(ego_demos, path)
    with pytest.raises(OSError, match="disk full"):
        save(ego_demos, tmp_path / "new.npz")
    monkeypatch.undo()
    assert path.read_bytes() == before
    assert_same(load(path), grid_demos)
    assert [p.name for p in tmp_path.iterdir()] == ["demos.npz"]  # no temporary, no half-written new file


def test_save_refuses_a_missing_folder_or_a_folder_target(grid_demos, tmp_path):
    with pytest.raises(DemosError, match="does not exist"):
        save(grid_demos, tmp_path / "missing" / "demos.npz")
    (tmp_path / "folder.npz").mkdir()
    with pytest.raises(DemosError, match="it is a folder"):
        save(grid_demos, tmp_path / "folder.npz")


# -- the file: every malformed case is a DemosError --------------------------------------------------------


def _arrays_and_header(path):
    with np.load(path, allow_pickle=False) as data:
        arrays = {name: data[name] for name in data.files}
    return arrays, json.loads(str(arrays.pop("header")))


def _rewrite(source, target, header=None, header_text=None, drop=(), **replace):
    """A copy of the file `source` at `target`, re-saved by NumPy with a changed header or arrays."""
    arrays, original = _arrays_and_header(source)
    if header is not None:
        original.update(header)
    text = json.dumps(original) if header_text is None else header_text
    arrays.update(replace)
    for name in drop:
        del arrays[name]
    np.savez_compressed(target, header=np.array(text), **arrays)
    return target


def _load_error(path):
    """The DemosError that loading `path` raises (any other exception fails the test)."""
    with pytest.raises(DemosError) as info:
        load(path)
    assert str(path) in str(info.value)
    return str(info.value)


def test_the_rewrite_helper_itself_makes_loadable_files(saved_file, grid_demos, tmp_path):
    assert_same(load(_rewrite(saved_file, tmp_path / "same.npz")), grid_demos)


def test_missing_file(tmp_path):
    assert "does not exist" in _load_error(tmp_path / "nope.npz")


def test_a_folder_is_not_a_file(tmp_path):
    assert "is a folder" in _load_error(tmp_path)


def test_empty_file(tmp_path):
    path = tmp_path / "empty.npz"
    path.write_bytes(b"")
    assert "not a readable demonstrations file" in _load_error(path)


def test_plain_text_file(tmp_path):
    path = tmp_path / "notes.npz"
    path.write_text("these are not demonstrations\n" * 20)
    assert "not a readable demonstrations file" in _load_error(path)


@pytest.mark.parametrize("keep", [1, 4, 10, 100, 0.25, 0.5, 0.9, -100, -22, -1])
def test_truncated_copies(saved_file, tmp_path, keep):
    raw = saved_file.read_bytes()
    cut = keep if isinstance(keep, int) and keep > 0 else (len(raw) + keep if isinstance(keep, int)
                                                          else int(keep * len(raw)))
    assert 0 < cut < len(raw)
    path = tmp_path / "truncated.npz"
    path.write_bytes(raw[:cut])
    assert "not a readable demonstrations file" in _load_error(path)


def _members(raw):
    """(name, first byte, end) of each zip member's compressed data in the file's bytes."""
    spans = []
    with zipfile.ZipFile(io.BytesIO(raw)) as archive:
        for info in archive.infolist():
            offset = info.header_offset
            assert raw[offset:offset + 4] == b"PK\x03\x04"
            name_length, extra_length = struct.unpack("<HH", raw[offset + 26:offset + 30])
            start = offset + 30 + name_length + extra_length
            assert info.compress_type == zipfile.ZIP_DEFLATED
            spans.append((info.filename, start, start + info.compress_size))
    return spans


def _central_directory(raw):
    """{member name: offset of its central directory entry}."""
    end = raw.rfind(b"PK\x05\x06")
    count, _, offset = struct.unpack("<HII", raw[end + 10:end + 20])
    entries = {}
    for _ in range(count):
        assert raw[offset:offset + 4] == b"PK\x01\x02"
        n, m, k = struct.unpack("<HHH", raw[offset + 28:offset + 34])
        entries[raw[offset + 46:offset + 46 + n].decode()] = offset
        offset += 46 + n + m + k
    return entries


def _load_or_error(path, original):
    """Loading a corrupted copy: a clean DemosError, or (flip in unused bits) exactly the original data."""
    try:
        loaded = load(path)
    except DemosError as error:
        assert str(path) in str(error)
        return "error"
    assert_same(loaded, original)
    return "loaded"


def test_a_wrong_stored_checksum_is_detected(saved_file, tmp_path):
    raw = saved_file.read_bytes()
    for name, entry in _central_directory(raw).items():
        corrupt = bytearray(raw)
        corrupt[entry + 16] ^= 0x01  # the member's CRC-32
        path = tmp_path / "crc.npz"
        path.write_bytes(bytes(corrupt))
        assert "not a readable demonstrations file" in _load_error(path), name


def test_bit_flipped_copies_give_a_demos_error_or_the_original_data(saved_file, grid_demos, tmp_path):
    raw = saved_file.read_bytes()
    rng = np.random.default_rng(0)
    copies = []
    for name, start, end in _members(raw):
        corrupt = bytearray(raw)
        corrupt[start] |= 0b110  # the first deflate block's type bits set to 11, which is reserved
        copies.append((f"{name} block type", corrupt))
        for position, bit in zip(rng.integers(start, end, 4), rng.integers(0, 8, 4)):
            corrupt = bytearray(raw)
            corrupt[position] ^= 1 << int(bit)
            copies.append((f"{name} byte {position} bit {bit}", corrupt))
    failures = []
    for what, corrupt in copies:
        path = tmp_path / "flipped.npz"
        path.write_bytes(bytes(corrupt))
        try:
            _load_or_error(path, grid_demos)
        except AssertionError:
            raise
        except Exception as error:
            failures.append(f"{what}: {type(error).__module__}.{type(error).__name__}: {error}")
    assert not failures, "\n".join(failures)


def test_minimal_corrupt_deflate_stream(saved_file, tmp_path):
    raw = saved_file.read_bytes()
    (_, start, _), = [m for m in _members(raw) if m[0] == "header.npy"]
    corrupt = bytearray(raw)
    corrupt[start] |= 0b110  # BTYPE = 11: "invalid block type"
    path = tmp_path / "deflate.npz"
    path.write_bytes(bytes(corrupt))
    _load_error(path)


def test_unsupported_compression_method(saved_file, tmp_path):
    raw = saved_file.read_bytes()
    corrupt = bytearray(raw)
    entry = _central_directory(raw)["header.npy"]
    corrupt[entry + 10:entry + 12] = struct.pack("<H", 99)
    path = tmp_path / "method.npz"
    path.write_bytes(bytes(corrupt))
    _load_error(path)


def _npy_member(header_text, payload=b"\0" * 16):
    header_text += " " * (-(len(header_text) + 11) % 64) + "\n"
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(header_text)) + header_text.encode() + payload


def _zip_with(path, source, **members):
    """A copy of the npz `source` with some members' raw `.npy` bytes replaced."""
    with zipfile.ZipFile(source) as old, zipfile.ZipFile(path, "w") as new:
        for info in old.infolist():
            stem = info.filename[:-4]
            new.writestr(info.filename, members.pop(stem) if stem in members else old.read(info))
        for stem, content in members.items():
            new.writestr(stem + ".npy", content)
    return path


def test_npy_header_with_an_unclosed_bracket(saved_file, tmp_path):
    member = _npy_member("{'descr': '<i8', 'fortran_order': False, 'shape': (3, ")
    _load_error(_zip_with(tmp_path / "token.npz", saved_file, actions=member))


def test_npy_header_claiming_an_enormous_array(saved_file, tmp_path):
    member = _npy_member("{'descr': '|u1', 'fortran_order': False, 'shape': (%d,), }" % 2**62)
    _load_error(_zip_with(tmp_path / "huge.npz", saved_file, observations=member))


@pytest.mark.parametrize("header_text", [
    "{'descr': '<i8', 'fortran_order': False, 'shape': (3,), 'bogus' }",  # not a literal
    "{'descr': '<i8', 'shape': (3,), }",  # a key missing
    "{'descr': 'not-a-dtype', 'fortran_order': False, 'shape': (3,), }",
    "{'descr': '<i8', 'fortran_order': False, 'shape': (-3,), }",
])
def test_npy_header_that_does_not_parse(saved_file, tmp_path, header_text):
    member = _npy_member(header_text)
    assert "not a readable demonstrations file" in _load_error(_zip_with(tmp_path / "bad.npz", saved_file,
                                                                          actions=member))


def test_array_shorter_than_its_header_says(saved_file, tmp_path):
    member = _npy_member("{'descr': '<i8', 'fortran_order': False, 'shape': (1000,), }", b"\0" * 80)
    assert "not a readable demonstrations file" in _load_error(_zip_with(tmp_path / "short.npz", saved_file,
                                                                          actions=member))


def test_a_plain_npy_file(tmp_path):
    path = tmp_path / "array.npz"
    with open(path, "wb") as file:
        np.save(file, np.arange(10))
    _load_error(path)


def test_a_foreign_npz(tmp_path):
    rng = np.random.default_rng(0)
    path = tmp_path / "foreign.npz"
    np.savez(path, weights=rng.normal(size=(3, 4)), ids=rng.integers(0, 9, 5))
    assert "not a rilnav demonstrations file (no header)" in _load_error(path)


def test_a_foreign_npz_with_rilnav_array_names_but_no_header(saved_file, tmp_path):
    arrays, _ = _arrays_and_header(saved_file)
    path = tmp_path / "headless.npz"
    np.savez_compressed(path, **arrays)
    assert "no header" in _load_error(path)


@pytest.mark.parametrize("header_text", [
    json.dumps({"format": "some-other-format", "version": 1}),
    json.dumps(["rilnav-demonstrations", 1]),
    json.dumps("rilnav-demonstrations"),
    "42",
])
def test_a_header_of_another_format(saved_file, tmp_path, header_text):
    path = _rewrite(saved_file, tmp_path / "other.npz", header_text=header_text)
    assert "is not a rilnav demonstrations file" in _load_error(path)


@pytest.mark.parametrize("header_text", ["{not json", "", '{"format": '])
def test_a_header_that_is_not_json(saved_file, tmp_path, header_text):
    path = _rewrite(saved_file, tmp_path / "garbled.npz", header_text=header_text)
    assert "not a readable demonstrations file" in _load_error(path)


def test_a_numeric_header(saved_file, tmp_path):
    arrays, _ = _arrays_and_header(saved_file)
    path = tmp_path / "numeric.npz"
    np.savez_compressed(path, header=np.arange(4), **arrays)
    _load_error(path)


@pytest.mark.parametrize("version", [99, 0, 2, "1", None])
def test_a_wrong_format_version(saved_file, tmp_path, version):
    path = _rewrite(saved_file, tmp_path / "version.npz", header={"version": version})
    message = _load_error(path)
    assert f"format version {version!r}" in message and "reads version 1" in message


def test_a_missing_version(saved_file, tmp_path):
    arrays, header = _arrays_and_header(saved_file)
    del header["version"]
    path = _rewrite(saved_file, tmp_path / "noversion.npz", header_text=json.dumps(header))
    assert "format version None" in _load_error(path)


@pytest.mark.parametrize("config, words", [
    ({"height": -3}, "height"),
    ({"obs_mode": "pixels"}, "obs_mode"),
    ({"colour": "red"}, "colour"),
    ({"layout": "A.X\nXXX\nX.G"}, "layout"),
    ({"max_steps": 2.5}, "max_steps"),
])
def test_a_header_whose_config_is_invalid(saved_file, tmp_path, config, words):
    _, header = _arrays_and_header(saved_file)
    path = _rewrite(saved_file, tmp_path / "config.npz", header={"config": {**header["config"], **config}})
    message = _load_error(path)
    assert "invalid header or config" in message and words in message


@pytest.mark.parametrize("config", [None, [], "grid", 7])
def test_a_header_whose_config_is_not_a_mapping(saved_file, tmp_path, config):
    path = _rewrite(saved_file, tmp_path / "config.npz", header={"config": config})
    assert "invalid header or config" in _load_error(path)


@pytest.mark.parametrize("key", ["config", "attempts", "attempt_successes", "attempt_collisions"])
def test_a_header_missing_a_key(saved_file, tmp_path, key):
    _, header = _arrays_and_header(saved_file)
    del header[key]
    path = _rewrite(saved_file, tmp_path / "key.npz", header_text=json.dumps(header))
    assert "invalid header or config" in _load_error(path)


def test_a_header_with_bad_attempt_counts(saved_file, tmp_path):
    path = _rewrite(saved_file, tmp_path / "attempts.npz", header={"attempts": 3})
    assert "attempts=3 is fewer than the 20 kept" in _load_error(path)
    path = _rewrite(saved_file, tmp_path / "attempts.npz", header={"attempts": "many"})
    assert "must be an integer" in _load_error(path)


def test_a_header_of_another_world(saved_file, tmp_path):
    """A valid config that does not match the arrays (egocentric header over grid observations)."""
    _, header = _arrays_and_header(saved_file)
    path = _rewrite(saved_file, tmp_path / "world.npz", header={"config": {**header["config"],
                                                                          "obs_mode": "egocentric"}})
    assert "observations have shape" in _load_error(path)


@pytest.mark.parametrize("name", ["actions", "final_observations", "map_seeds"])
def test_a_missing_array(saved_file, tmp_path, name):
    path = _rewrite(saved_file, tmp_path / "missing.npz", drop=(name,))
    assert f"lacks the arrays {name}" in _load_error(path)


def test_inconsistent_arrays_in_a_file(saved_file, grid_demos, tmp_path):
    actions = np.array(grid_demos.actions)
    actions[0] = 9
    path = _rewrite(saved_file, tmp_path / "actions.npz", actions=actions)
    assert "actions must be in 0..3" in _load_error(path)
    path = _rewrite(saved_file, tmp_path / "rewards.npz", rewards=np.full(grid_demos.n_transitions, np.nan))
    assert "rewards must be finite" in _load_error(path)
    path = _rewrite(saved_file, tmp_path / "scalar.npz", actions=np.array(3))
    _load_error(path)
    path = _rewrite(saved_file, tmp_path / "text.npz", map_seeds=np.array(["a"] * grid_demos.n_episodes))
    _load_error(path)


class _Payload:
    """Unpickling this object would create a folder: the sign that a file was unpickled."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return os.makedirs, (self.marker,)


@pytest.mark.parametrize("member", ["header", "observations", "map_seeds"])
def test_a_pickle_containing_npz_is_not_unpickled(saved_file, tmp_path, member):
    marker = tmp_path / "unpickled"
    arrays, header = _arrays_and_header(saved_file)
    arrays["header"] = np.array(json.dumps(header))
    arrays[member] = np.array([_Payload(marker)], dtype=object)
    path = tmp_path / "pickle.npz"
    np.savez(path, **arrays)  # saving pickles the object array
    with np.load(path, allow_pickle=True) as data:  # the file really holds a pickle (loaded here, on purpose)
        data[member]
    assert marker.is_dir()
    marker.rmdir()
    _load_error(path)
    assert not marker.exists()


def test_load_reads_arrays_without_pickle(saved_file, monkeypatch):
    seen = []
    real_read_array = np.lib.format.read_array

    def spy(*args, **kwargs):
        seen.append(kwargs.get("allow_pickle"))
        return real_read_array(*args, **kwargs)

    monkeypatch.setattr(np.lib.format, "read_array", spy)
    load(saved_file)
    assert seen and set(seen) == {False}


# -- collection -----------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def crowded_successes():
    return collect_demonstrations(CROWDED, 25, policy=ShortestPathPolicy(CROWDED))


def test_by_default_only_successes_are_kept(crowded_successes):
    d = crowded_successes
    assert d.n_episodes == 25 and d.episode_success.all() and not d.episode_collision.any()
    assert d.attempts > 25 and d.attempt_successes == 25 and d.attempt_collisions > 0
    assert d.attempt_successes + d.attempt_collisions <= d.attempts
    assert d.summary()["success_rate"] == pytest.approx(25 / d.attempts)
    assert d.summary()["collision_rate"] == pytest.approx(d.attempt_collisions / d.attempts)
    # rewards: a success ends with the goal reward
    last = d.rewards[d.episode_starts + d.episode_lengths - 1]
    assert np.allclose(last, CROWDED.reward_goal + CROWDED.reward_step)


def test_the_kept_successes_are_those_of_the_first_attempts(crowded_successes):
    d = crowded_successes
    everything = collect_demonstrations(CROWDED, d.attempts, include_failures=True,
                                        policy=ShortestPathPolicy(CROWDED))
    assert everything.attempts == d.attempts and everything.episode_success[-1]  # the last attempt was kept
    assert everything.attempt_successes == 25 and everything.attempt_collisions == d.attempt_collisions
    successes = everything.select_episodes(np.flatnonzero(everything.episode_success))
    for name in ARRAYS:
        assert np.array_equal(getattr(successes, name), getattr(d, name)), name


def test_include_failures_keeps_them_and_the_rates_are_the_kept_shares(mixed_demos):
    d = mixed_demos
    assert d.n_episodes == d.attempts == 30
    assert 0 < d.episode_success.sum() < 30 and d.episode_collision.any()
    assert d.attempt_successes == int(d.episode_success.sum())
    assert d.attempt_collisions == int(d.episode_collision.sum())
    assert d.summary()["success_rate"] == pytest.approx(d.episode_success.mean())
    assert d.summary()["collision_rate"] == pytest.approx(d.episode_collision.mean())


def test_truncated_episodes_are_neither_success_nor_collision():
    config = GridNavConfig(max_steps=5)
    d = collect_demonstrations(config, 20, include_failures=True, policy=RandomPolicy(0))
    truncated = ~d.episode_success & ~d.episode_collision
    assert truncated.any() and (d.episode_lengths[truncated] == 5).all()
    assert (d.episode_lengths <= 5).all()
    for e in np.flatnonzero(truncated):
        assert np.allclose(episode(d, e)[2], config.reward_step)
    assert d.summary()["success_rate"] + d.summary()["collision_rate"] < 1.0


def test_progress_reports_each_batch(crowded_successes):
    calls = []
    d = collect_demonstrations(CROWDED, 25, batch_size=16, policy=ShortestPathPolicy(CROWDED),
                               progress=lambda *args: calls.append(args))
    assert len(calls) >= 2 and calls[-1] == (25, d.attempts, 25)
    assert all(a[0] <= b[0] and a[1] < b[1] for a, b in zip(calls, calls[1:]))
    assert d.attempts == crowded_successes.attempts


@pytest.mark.parametrize("episodes", [0, -1, True, 2.0, "3"])
def test_collection_rejects_bad_episode_counts(episodes):
    with pytest.raises(ValueError, match="episodes"):
        collect_demonstrations(GridNavConfig(), episodes)


def test_collection_rejects_bad_batch_sizes():
    with pytest.raises(ValueError, match="batch_size"):
        collect_demonstrations(GridNavConfig(), 2, batch_size=0)


def test_results_do_not_depend_on_the_batch_size(grid_demos, crowded_successes):
    with_failures = collect_demonstrations(CROWDED, 30, include_failures=True, batch_size=1,
                                           policy=ShortestPathPolicy(CROWDED))
    for batch_size in (7, 64, 1024):
        assert_same(collect_demonstrations(GridNavConfig(), 20, batch_size=batch_size), grid_demos)
        assert_same(collect_demonstrations(CROWDED, 25, batch_size=batch_size, policy=ShortestPathPolicy(CROWDED)),
                    crowded_successes)
        assert_same(collect_demonstrations(CROWDED, 30, include_failures=True, batch_size=batch_size,
                                           policy=ShortestPathPolicy(CROWDED)), with_failures)


def test_the_same_seed_gives_the_same_dataset(grid_demos):
    assert_same(collect_demonstrations(GridNavConfig(), 20, seed=0), grid_demos)


def test_different_dataset_seeds_use_disjoint_maps(grid_demos):
    seeds = [set(grid_demos.map_seeds.tolist())]
    for dataset_seed in (1, 2, 65535):
        seeds.append(set(collect_demonstrations(GridNavConfig(), 20, seed=dataset_seed).map_seeds.tolist()))
    assert all(len(s) == 20 for s in seeds)
    for i in range(len(seeds)):
        for j in range(i + 1, len(seeds)):
            assert not seeds[i] & seeds[j]
    assert (grid_demos.map_episodes == 0).all()


def _replay(d, e):
    observations, actions, rewards, final = episode(d, e)
    state = core.reset(d.config, [int(d.map_seeds[e])], episodes=[int(d.map_episodes[e])])
    success = collision = False
    for t, action in enumerate(actions):
        assert np.array_equal(core.observe(state)[0], observations[t]), (e, t)
        state, reward, terminated, truncated, info = core.step(state, np.array([action]))
        assert reward[0] == rewards[t], (e, t)
        done = bool(terminated[0] or truncated[0])
        assert done == (t == len(actions) - 1), (e, t)  # the episode ends exactly at its last action
        success |= bool(info["success"][0])
        collision |= bool(info["collision"][0])
    assert np.array_equal(core.observe(state)[0], final), e
    assert (success, collision) == (bool(d.episode_success[e]), bool(d.episode_collision[e])), e


@pytest.mark.parametrize("fixture", ["grid_demos", "ego_demos", "layout_demos", "mixed_demos"])
def test_every_recorded_episode_replays_exactly(fixture, request):
    d = request.getfixturevalue(fixture)
    for e in range(d.n_episodes):
        _replay(d, e)


def test_a_loaded_file_replays_exactly(saved_file):
    d = load(saved_file)
    for e in range(d.n_episodes):
        _replay(d, e)


# -- observation contents, masks, identity ----------------------------------------------------------------


@pytest.mark.parametrize("change, message", [
    (lambda d: {"observations": d.observations * 2}, "must lie in \\[0, 1\\]"),
    (lambda d: {"observations": d.observations.astype(np.float32) / 2}, "not floats"),
    (lambda d: {"map_seeds": -np.ones(d.n_episodes, dtype=np.int64)}, "map_seeds must be >= 0"),
    (lambda d: {"actions": 3}, "must be an array"),
])
def test_observation_contents_and_scalars_are_checked(grid_demos, change, message):
    with pytest.raises(DemosError, match=message):
        Demonstrations(**kwargs(grid_demos, **change(grid_demos)))


def test_egocentric_observations_must_lie_in_their_box(ego_demos):
    with pytest.raises(DemosError, match="must lie in \\[-1.0, 1.0\\]"):
        Demonstrations(**kwargs(ego_demos, observations=ego_demos.observations * 3))


def test_select_episodes_takes_a_boolean_mask(grid_demos):
    mask = np.zeros(grid_demos.n_episodes, dtype=bool)
    mask[[1, 4]] = True
    picked = grid_demos.select_episodes(mask)
    assert picked.map_seeds.tolist() == grid_demos.map_seeds[[1, 4]].tolist()
    with pytest.raises(ValueError, match="boolean episode mask"):
        grid_demos.select_episodes(mask[:-1])


def test_datasets_compare_by_identity_and_are_hashable(grid_demos):
    assert grid_demos == grid_demos and hash(grid_demos) == hash(grid_demos)
    assert grid_demos != grid_demos.select_episodes(np.arange(grid_demos.n_episodes))
