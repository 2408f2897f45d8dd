"""A live progress line per worker of a comparison: which seeds, which learner, its episodes and the time left.

The workers are other processes: each reports through a `Reporter` (a key and a shared dict of a
`multiprocessing.Manager`, so it travels to a spawned worker) at most every `INTERVAL` seconds, and the
coordinator's `Board` redraws the lines from a thread: in place on a terminal, and otherwise (a CI log) as new
lines when a worker's learner changes or every `QUIET` seconds."""

from __future__ import annotations

import multiprocessing
import os
import sys
import threading
import time
from multiprocessing.managers import SyncManager
from typing import Any, TextIO

from rilnav.experiments.backends import init_worker

INTERVAL = 1.0
"""Seconds between two reports of one worker (a report is a call to the coordinator's manager)."""
QUIET = 30.0
"""Seconds between two unchanged lines in a log that is not a terminal."""


class Reporter:
    """One worker's end: `report(learner=..., episodes=..., budget=...)`, throttled; picklable."""

    def __init__(self, shared: Any, key: str) -> None:
        self.shared, self.key = shared, key
        self._last = 0.0
        self._learner: str | None = None
        self._budget: int | None = None
        self._started = time.time()

    def __getstate__(self) -> dict:
        return {"shared": self.shared, "key": self.key}

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["shared"], state["key"])

    def learner(self, name: str, budget: int | None) -> None:
        """A new learner starts (always reported)."""
        self._learner, self._budget, self._started = name, budget, time.time()
        self._send(0, force=True)

    def episodes(self, done: int) -> None:
        """The learner's episodes so far (the slowest seed's, in a group)."""
        self._send(done)

    def _send(self, done: int, force: bool = False) -> None:
        now = time.time()
        if not force and now - self._last < INTERVAL:
            return
        self._last = now
        elapsed = now - self._started
        left = None
        if self._budget and done:
            left = elapsed * (self._budget - min(done, self._budget)) / done
        try:
            self.shared[self.key] = {"learner": self._learner, "episodes": done, "budget": self._budget,
                                     "elapsed": elapsed, "left": left}
        except (OSError, EOFError, BrokenPipeError):  # the coordinator is gone: nothing to tell
            pass


def format_line(key: str, status: dict) -> str:
    """`  seeds 0-2: DQfD, episode 340/1000, 0:41 so far, about 1:20 left` (episodes where the learner has a
    budget of them)."""
    episodes = f"episode {status['episodes']}/{status['budget']}, " if status.get("budget") else ""
    left = status.get("left")
    tail = f", about {_clock(left)} left" if left is not None else ""
    return f"  {key}: {status['learner']}, {episodes}{_clock(status['elapsed'])} so far{tail}"


def _clock(seconds: float) -> str:
    seconds = int(round(seconds))
    return f"{seconds // 60}:{seconds % 60:02d}"


class Board:
    """The coordinator's end: a shared dict the workers' `Reporter`s write, drawn every second while open."""

    def __init__(self, stream: TextIO = sys.stderr) -> None:
        self.stream = stream
        # The manager's server holds the coordinator's stderr: it dies with the coordinator like a worker does,
        # so a killed run leaves no process behind that keeps its output open.
        self.manager = SyncManager(ctx=multiprocessing.get_context("spawn"))
        self.manager.start(initializer=init_worker, initargs=(os.getpid(),))
        self.shared = self.manager.dict()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._draw, daemon=True)
        self._drawn = 0
        self._logged: dict[str, tuple[Any, float]] = {}
        self._lock = threading.Lock()

    def reporter(self, key: str) -> Reporter:
        return Reporter(self.shared, key)

    def say(self, text: str) -> None:
        """Print a line of the coordinator's above the workers' lines."""
        with self._lock:
            self.clear()
            self.stream.write(text + "\n")
            self.stream.flush()

    def __enter__(self) -> Board:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.manager.shutdown()

    def _draw(self) -> None:
        terminal = getattr(self.stream, "isatty", lambda: False)()
        while not self._stop.wait(1.0):
            try:
                statuses = dict(self.shared)
            except (OSError, EOFError, BrokenPipeError):
                return
            lines = [format_line(key, status) for key, status in sorted(statuses.items())]
            with self._lock:
                self._show(terminal, statuses, lines)

    def _show(self, terminal: bool, statuses: dict, lines: list[str]) -> None:
        if terminal:
            self.stream.write("\x1b[F\x1b[K" * self._drawn + "".join(line + "\n" for line in lines))
            self._drawn = len(lines)
        else:
            now = time.time()
            for key, status in sorted(statuses.items()):
                last = self._logged.get(key)
                if last is None or last[0] != status["learner"] or now - last[1] >= QUIET:
                    self.stream.write(format_line(key, status) + "\n")
                    self._logged[key] = (status["learner"], now)
        self.stream.flush()

    def clear(self) -> None:
        """Remove the drawn lines (before the coordinator prints its own)."""
        if self._drawn and getattr(self.stream, "isatty", lambda: False)():
            self.stream.write("\x1b[F\x1b[K" * self._drawn)
            self._drawn = 0
