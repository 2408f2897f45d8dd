"""A NumPy replay buffer (a ring of transitions, observations in their own dtype: uint8 for `grid`) and
the n-step return accumulator that feeds it."""

from __future__ import annotations

from collections import deque

import numpy as np


class ReplayBuffer:
    """Fixed-capacity ring buffer of (obs, action, return, next_obs, discount) transitions, where the target
    is `return + discount * max Q(next_obs)` and discount is 0 after termination (truncation bootstraps).
    Its arrays grow with the transitions stored (doubling, up to `capacity`), so memory follows the episodes
    actually played, not the capacity asked for; rows and sampling are those of a buffer made full size."""

    _FIRST_ROWS = 1024

    def __init__(self, capacity: int, obs_shape: tuple[int, ...], obs_dtype: np.dtype) -> None:
        self.capacity = capacity
        self.obs = np.zeros((0, *obs_shape), dtype=obs_dtype)
        self.next_obs = np.zeros((0, *obs_shape), dtype=obs_dtype)
        self.actions = np.zeros(0, dtype=np.int64)
        self.rewards = np.zeros(0, dtype=np.float32)
        self.discounts = np.zeros(0, dtype=np.float32)
        self.size = 0
        self._next = 0

    def reserve(self, rows: int) -> None:
        """Make room for `rows` transitions (at most `capacity`), keeping the stored ones in their rows."""
        held = len(self.actions)
        if rows <= held or held == self.capacity:
            return
        grown = min(self.capacity, max(rows, 2 * held, self._FIRST_ROWS))
        for name in ("obs", "next_obs", "actions", "rewards", "discounts"):
            old = getattr(self, name)
            new = np.zeros((grown, *old.shape[1:]), dtype=old.dtype)
            new[:held] = old
            setattr(self, name, new)

    def add(self, obs: np.ndarray, actions: np.ndarray, rewards: np.ndarray, next_obs: np.ndarray,
            discounts: np.ndarray) -> None:
        """Add a batch of transitions."""
        n = len(actions)
        if n == 0:
            return
        self.reserve(self.size + n)
        rows = (self._next + np.arange(n)) % self.capacity
        self.obs[rows], self.next_obs[rows] = obs, next_obs
        self.actions[rows], self.rewards[rows], self.discounts[rows] = actions, rewards, discounts
        self._next = (self._next + n) % self.capacity
        self.size = min(self.size + n, self.capacity)

    def sample(self, batch_size: int, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
        rows = rng.integers(0, self.size, size=batch_size)
        return self.obs[rows], self.actions[rows], self.rewards[rows], self.next_obs[rows], self.discounts[rows]


class NStepReturns:
    """Turns each env's stream of one-step transitions into n-step ones: (s_t, a_t, sum_k gamma^k r_{t+k},
    s_{t+m}, gamma^m or 0 if the episode terminated), m = n, or fewer at the end of an episode."""

    def __init__(self, n: int, gamma: float, num_envs: int) -> None:
        self.n, self.gamma = n, gamma
        self._queues: list[deque] = [deque() for _ in range(num_envs)]

    def push(self, obs: np.ndarray, actions: np.ndarray, rewards: np.ndarray, next_obs: np.ndarray,
             terminated: np.ndarray, done: np.ndarray, envs: np.ndarray | None = None
             ) -> tuple[np.ndarray, ...] | None:
        """Add one vector step (row j of the arrays comes from env `envs[j]`, default j); returns the finished
        n-step transitions as arrays (or None)."""
        out: list[tuple] = []
        envs = np.arange(len(actions)) if envs is None else envs
        for i, env in enumerate(envs):
            queue = self._queues[env]
            queue.append((obs[i], actions[i], rewards[i]))
            if done[i]:
                while queue:
                    out.append(self._emit(queue, next_obs[i], bool(terminated[i])))
                    queue.popleft()
            elif len(queue) == self.n:
                out.append(self._emit(queue, next_obs[i], False))
                queue.popleft()
        if not out:
            return None
        return tuple(np.stack(column) for column in zip(*out, strict=True))

    def _emit(self, queue: deque, next_obs: np.ndarray, terminated: bool) -> tuple:
        ret = sum(self.gamma**k * reward for k, (_, _, reward) in enumerate(queue))
        discount = 0.0 if terminated else self.gamma ** len(queue)
        first_obs, first_action, _ = queue[0]
        return first_obs, first_action, ret, next_obs.copy(), discount
