"""Human play, headless: key events posted to pygame drive the window; finished episodes are recorded."""

import numpy as np
import pygame
import pytest

from rilnav import GridNavConfig, demos
from rilnav.cli.main import main
from rilnav.expert import ExpertPolicy
from rilnav.play import Player

CORRIDOR = "A.G\n..."


def post_keys(*keys):
    for key in keys:
        pygame.event.post(pygame.event.Event(pygame.KEYDOWN, key=key))


def play_keys(player, *keys):
    player.open()
    post_keys(*keys, pygame.K_ESCAPE)
    player.run()
    player.close()
    return player


def test_arrow_keys_play_and_every_finished_episode_is_appended(tmp_path):
    record = tmp_path / "human.npz"
    player = play_keys(Player(GridNavConfig(layout=CORRIDOR), record=record),
                       pygame.K_RIGHT, pygame.K_RIGHT,                  # episode 1: straight to the goal
                       pygame.K_DOWN, pygame.K_RIGHT, pygame.K_RIGHT, pygame.K_UP)  # episode 2: the long way
    assert player.finished == 2 and player.recorded == 2
    data = demos.load(record)
    assert data.n_episodes == 2 and data.episode_lengths.tolist() == [2, 4]
    assert data.actions.tolist() == [3, 3, 1, 3, 3, 0]
    assert data.episode_success.all() and data.map_episodes.tolist() == [0, 1]
    # A second session appends to the same file.
    play_keys(Player(GridNavConfig(layout=CORRIDOR), record=record), pygame.K_RIGHT, pygame.K_RIGHT)
    assert demos.load(record).n_episodes == 3


def test_r_restarts_the_map_and_drops_the_unfinished_episode(tmp_path):
    config = GridNavConfig(n_agents=0, min_goal_distance=5)
    record = tmp_path / "human.npz"
    player = Player(config, seed=3, record=record)
    player.open()
    start = player.env.state.copy()
    safe_move = int(ExpertPolicy(config).act_state(start)[0])  # cannot end the episode: the goal is 5+ away
    key = [pygame.K_UP, pygame.K_DOWN, pygame.K_LEFT, pygame.K_RIGHT][safe_move]
    post_keys(key, pygame.K_r, pygame.K_ESCAPE)
    player.run()
    player.close()
    assert player.finished == 0 and not record.exists()
    state = player.env.state
    assert state.steps[0] == 0 and state.episode[0] == 0
    assert np.array_equal(state.agent, start.agent) and np.array_equal(state.obstacles, start.obstacles)


def test_a_collision_is_recorded_as_a_failed_episode(tmp_path):
    record = tmp_path / "human.npz"
    play_keys(Player(GridNavConfig(layout="A.G\nX.."), record=record), pygame.K_DOWN)
    data = demos.load(record)
    assert data.episode_collision.tolist() == [True] and data.episode_success.tolist() == [False]


def test_a_collision_the_agent_plays_on_from_is_recorded_with_the_success(tmp_path):
    record = tmp_path / "human.npz"  # collisions do not end the episode: into X, put back, then to the goal
    config = GridNavConfig(layout="AX.\n..G", collision_ends_episode=False)
    play_keys(Player(config, record=record), pygame.K_RIGHT, pygame.K_DOWN, pygame.K_RIGHT, pygame.K_RIGHT)
    data = demos.load(record)
    assert data.actions.tolist() == [3, 1, 3, 3]
    assert data.episode_success.tolist() == [True] and data.episode_collision.tolist() == [True]
    assert data.summary()["collision_rate"] == 1.0


def test_closing_the_window_quits():
    player = Player(GridNavConfig())
    player.open()
    pygame.event.post(pygame.event.Event(pygame.QUIT))
    player.run()
    assert not player.running
    player.close()


def test_recording_into_a_file_from_another_world_is_refused(tmp_path):
    record = tmp_path / "human.npz"
    play_keys(Player(GridNavConfig(layout=CORRIDOR), record=record), pygame.K_RIGHT, pygame.K_RIGHT)
    with pytest.raises(demos.DemosError, match="another world"):
        Player(GridNavConfig(), record=record)


def test_rilnav_play_records_from_posted_key_events(tmp_path, capsys):
    layout = tmp_path / "map.txt"
    layout.write_text(CORRIDOR)
    record = tmp_path / "me.npz"
    pygame.display.init()
    post_keys(pygame.K_RIGHT, pygame.K_RIGHT, pygame.K_ESCAPE)
    assert main(["play", "--layout", str(layout), "--record", str(record)]) == 0
    assert "played 1 episodes, 1 recorded" in capsys.readouterr().out
    assert demos.load(record).actions.tolist() == [3, 3]


def test_rilnav_play_bad_record_folder_exits_2(tmp_path, capsys):
    assert main(["play", "--record", str(tmp_path / "missing" / "me.npz")]) == 2
    assert "does not exist" in capsys.readouterr().err
