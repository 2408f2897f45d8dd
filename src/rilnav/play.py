"""Human demonstrations: play the grid world in a pygame window (arrow keys move, R restarts the map, Esc
quits) and, when recording, append every finished episode to a demonstrations file."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rilnav import demos
from rilnav.env import render
from rilnav.env.config import GridNavConfig
from rilnav.env.gym_env import GridNavEnv

STATUS_PIXELS = 28
CELL_PIXELS = 48


@dataclass
class _Episode:
    """The current episode's transitions, kept until it ends."""

    observations: list[np.ndarray] = field(default_factory=list)
    actions: list[int] = field(default_factory=list)
    rewards: list[float] = field(default_factory=list)
    collided: bool = False


class Player:
    """One play session: `open()`, then `run()` until Esc or the window closes (or `handle()` events)."""

    def __init__(self, config: GridNavConfig, seed: int = 0, record: str | Path | None = None, fps: int = 30) -> None:
        self.config = config
        self.seed = seed
        self.record = Path(record) if record is not None else None
        if self.record is not None:
            demos.check_writable(self.record)
            if self.record.exists():
                existing = demos.load(self.record)
                if existing.config != config:
                    raise demos.DemosError(f"{self.record} was recorded in another world; record to a new file")
        self.fps = fps
        self.env = GridNavEnv(config=config)
        self.recorded = 0
        self.finished = 0
        self.message = ""
        self.running = False
        self._pygame: Any = None
        self._screen: Any = None
        self._font: Any = None
        self._episode = _Episode()
        self._obs: np.ndarray | None = None
        self._return = 0.0

    def open(self) -> None:
        os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
        import pygame  # lazy: pygame starts SDL and greets on stdout; only a window needs it

        self._pygame = pygame
        pygame.display.init()
        pygame.font.init()
        pygame.display.set_caption("rilnav play: arrows move, R restarts, Esc quits")
        size = (self.config.width * CELL_PIXELS, self.config.height * CELL_PIXELS + STATUS_PIXELS)
        self._screen = pygame.display.set_mode(size)
        self._font = pygame.font.Font(None, 22)
        self._start(self.env.reset(seed=self.seed)[0])
        self.running = True
        self.draw()

    def _start(self, obs: np.ndarray) -> None:
        self._obs = obs
        self._episode = _Episode()
        self._return = 0.0

    def handle(self, event: Any) -> None:
        """React to one pygame event."""
        pygame = self._pygame
        if event.type == pygame.QUIT or (event.type == pygame.KEYDOWN and event.key == pygame.K_ESCAPE):
            self.running = False
            return
        if event.type != pygame.KEYDOWN:
            return
        if event.key == pygame.K_r:
            self.message = "restarted"
            self._start(self.env.reset(options={"episode": int(self.env.state.episode[0])})[0])
            return
        keys = {pygame.K_UP: 0, pygame.K_DOWN: 1, pygame.K_LEFT: 2, pygame.K_RIGHT: 3}
        if event.key in keys:
            self._move(keys[event.key])

    def _move(self, action: int) -> None:
        state = self.env.state
        seed, episode = int(state.seed[0]), int(state.episode[0])
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._episode.observations.append(self._obs)
        self._episode.actions.append(action)
        self._episode.rewards.append(reward)
        self._episode.collided |= info["collision"]
        self._return += reward
        self._obs = obs
        if terminated or truncated:
            self.finished += 1
            outcome = "goal!" if info["success"] else ("collision" if info["collision"] else "out of steps")
            if self.record is not None:
                self._save(obs, info["success"], seed, episode)
                outcome += f", recorded ({self.recorded} in {self.record.name})"
            self.message = outcome
            self._start(self.env.reset()[0])

    def _save(self, final_obs: np.ndarray, success: bool, seed: int, episode: int) -> None:
        e = self._episode
        new = demos.Demonstrations(
            observations=np.stack(e.observations), actions=np.array(e.actions), rewards=np.array(e.rewards),
            episode_starts=np.array([0]), final_observations=final_obs[None], episode_success=np.array([success]),
            episode_collision=np.array([e.collided]), map_seeds=np.array([seed], dtype=np.uint64),
            map_episodes=np.array([episode]), config=self.config,
        )
        assert self.record is not None
        if self.record.exists():
            new = demos.concatenate([demos.load(self.record), new])
        demos.save(new, self.record)
        self.recorded += 1

    def draw(self) -> None:
        pygame = self._pygame
        frame = render.rgb_frame(self.env.state, cell=CELL_PIXELS)
        self._screen.fill((30, 30, 35))
        self._screen.blit(pygame.surfarray.make_surface(frame.transpose(1, 0, 2)), (0, 0))
        steps = int(self.env.state.steps[0])
        hint = self.message or "arrows move, R restarts, Esc quits"
        status = f"map {int(self.env.state.episode[0])}  step {steps}  return {self._return:+.2f}  {hint}"
        text = self._font.render(status, True, (230, 230, 230))
        self._screen.blit(text, (6, self.config.height * CELL_PIXELS + 6))
        pygame.display.flip()

    def run(self) -> None:
        """Process events until Esc or the window is closed."""
        pygame = self._pygame
        clock = pygame.time.Clock()
        while self.running:
            for event in pygame.event.get():
                self.handle(event)
                if not self.running:
                    break
            self.draw()
            clock.tick(self.fps)

    def close(self) -> None:
        if self._pygame is not None:
            self._pygame.display.quit()


def play(config: GridNavConfig, seed: int = 0, record: str | Path | None = None) -> Player:
    """Open a window and play until Esc; returns the finished session (its counts)."""
    player = Player(config, seed=seed, record=record)
    player.open()
    try:
        player.run()
    finally:
        player.close()
    return player
