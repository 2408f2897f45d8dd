"""A NumPy replay buffer (a ring of transitions, observations in their own dtype: uint8 for `grid`), the
n-step return accumulator that feeds it, and demonstrations turned into the same transitions (DQfD, SQIL)."""

from __future__ import annotations

from collections import deque

import numpy as np

from rilnav.demos import Demonstrations

COLUMNS = ("obs", "actions", "rewards", "next_obs", "discounts")
"""A transition's columns, in the order `add` takes and `sample` returns them."""
ONE_STEP_COLUMNS = ("one_step_rewards", "one_step_next_obs", "one_step_discounts")
"""With `one_step=True` (DQfD), each n-step transition also carries its first step's reward, next observation and
discount, so one sampled row gives both the 1-step and the n-step target."""


class ReplayBuffer:
    """Fixed-capacity ring buffer of (obs, action, return, next_obs, discount) transitions, where the target
    is `return + discount * max Q(next_obs)` and discount is 0 after termination (truncation bootstraps).
    Its arrays grow with the transitions stored (doubling, up to `capacity`), so memory follows the episodes
    actually played, not the capacity asked for; rows and sampling are those of a buffer made full size."""

    _FIRST_ROWS = 1024

    def __init__(self, capacity: int, obs_shape: tuple[int, ...], obs_dtype: np.dtype, one_step: bool = False) -> None:
        self.capacity, self.one_step = capacity, one_step
        self.obs = np.zeros((0, *obs_shape), dtype=obs_dtype)
        self.next_obs = np.zeros((0, *obs_shape), dtype=obs_dtype)
        self.actions = np.zeros(0, dtype=np.int64)
        self.rewards = np.zeros(0, dtype=np.float32)
        self.discounts = np.zeros(0, dtype=np.float32)
        if one_step:
            self.one_step_rewards = np.zeros(0, dtype=np.float32)
            self.one_step_next_obs = np.zeros((0, *obs_shape), dtype=obs_dtype)
            self.one_step_discounts = np.zeros(0, dtype=np.float32)
        self.size = 0
        self._next = 0

    @property
    def columns(self) -> tuple[str, ...]:
        return COLUMNS + ONE_STEP_COLUMNS if self.one_step else COLUMNS

    def reserve(self, rows: int) -> None:
        """Make room for `rows` transitions (at most `capacity`), keeping the stored ones in their rows."""
        held = len(self.actions)
        if rows <= held or held == self.capacity:
            return
        grown = min(self.capacity, max(rows, 2 * held, self._FIRST_ROWS))
        for name in self.columns:
            old = getattr(self, name)
            new = np.zeros((grown, *old.shape[1:]), dtype=old.dtype)
            new[:held] = old
            setattr(self, name, new)

    def add(self, *columns: np.ndarray) -> None:
        """Add a batch of transitions: one array per column of `columns`, in that order."""
        if len(columns) != len(self.columns):
            raise ValueError(f"a transition has {len(self.columns)} columns here, got {len(columns)}")
        n = len(columns[1])
        if n == 0:
            return
        self.reserve(self.size + n)
        rows = (self._next + np.arange(n)) % self.capacity
        for name, values in zip(self.columns, columns, strict=True):
            getattr(self, name)[rows] = values
        self._next = (self._next + n) % self.capacity
        self.size = min(self.size + n, self.capacity)

    def rows(self, rows: np.ndarray) -> tuple[np.ndarray, ...]:
        """The transitions at `rows`, one array per column (`take`: the same rows as indexing, in less time)."""
        return tuple(getattr(self, name).take(rows, axis=0) for name in self.columns)

    def sample(self, batch_size: int, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
        return self.rows(rng.integers(0, self.size, size=batch_size))


class NStepReturns:
    """Turns each env's stream of one-step transitions into n-step ones: (s_t, a_t, sum_k gamma^k r_{t+k},
    s_{t+m}, gamma^m or 0 if the episode terminated), m = n, or fewer at the end of an episode; with
    `one_step`, followed by the first step's (r_t, s_{t+1}, gamma or 0)."""

    def __init__(self, n: int, gamma: float, num_envs: int, one_step: bool = False) -> None:
        self.n, self.gamma, self.one_step = n, gamma, one_step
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
        first_obs, first_action, first_reward = queue[0]
        transition = (first_obs, first_action, ret, next_obs.copy(), discount)
        if not self.one_step:
            return transition
        last = len(queue) == 1
        one_next = next_obs.copy() if last else queue[1][0]
        return (*transition, first_reward, one_next, 0.0 if terminated and last else self.gamma)


def demonstration_metrics(demos: Demonstrations, transitions: tuple[np.ndarray, ...]) -> dict[str, int]:
    """What a learner that replays demonstrations records of them: episodes, and the transitions they became."""
    return {"demonstrations": demos.n_episodes, "demonstration_transitions": int(len(transitions[1]))}


def demonstration_transitions(demos: Demonstrations, n_step: int, gamma: float, reward: float | None = None,
                              one_step: bool = False) -> tuple[np.ndarray, ...]:
    """The demonstrations as replay columns (`COLUMNS`, with `ONE_STEP_COLUMNS` when `one_step`), n-step returns
    within each episode, in episode order. `reward`: every step's reward replaced by this (SQIL's +1)."""
    obs, actions, rewards, next_obs, terminated = demos.transitions()
    if reward is not None:
        rewards = np.full(len(actions), reward, dtype=np.float64)
    accumulator = NStepReturns(n_step, gamma, 1, one_step)
    starts = np.append(demos.episode_starts, demos.n_transitions)
    out: list[tuple[np.ndarray, ...]] = []
    zero = np.zeros(1, dtype=np.int64)
    for first, end in zip(starts[:-1], starts[1:], strict=True):
        for row in range(int(first), int(end)):
            done = row == end - 1
            finished = accumulator.push(obs[row:row + 1], actions[row:row + 1], rewards[row:row + 1],
                                        next_obs[row:row + 1], terminated[row:row + 1], np.array([done]), zero)
            if finished is not None:
                out.append(finished)
    if not out:
        raise ValueError("the demonstrations hold no transitions")
    columns = [np.concatenate(parts) for parts in zip(*out, strict=True)]
    for index in [2, 4] + ([5, 7] if one_step else []):  # returns and discounts as the buffer stores them
        columns[index] = columns[index].astype(np.float32)
    return tuple(columns)
