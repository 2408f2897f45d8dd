"""Memory a command will need, checked before it runs: what this process can still allocate (physical memory,
a cgroup's limit, the address-space limit of `ulimit -v`), and a one-line `ValueError` naming the fields that
drive an estimate past it. The estimates themselves belong to the layers that know the sizes (the env's
batches, the learners' networks and buffers); this module only adds them up and compares.

NumPy only, no torch: every layer may use it."""

from __future__ import annotations

import os
import resource
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

_CGROUP = Path("/sys/fs/cgroup")


@dataclass(frozen=True)
class Need:
    """Bytes one part of a run will hold at its peak, and the fields or options that set its size."""

    what: str
    """e.g. "replay buffer"."""
    bytes: int
    fields: str
    """e.g. "buffer_size"; named in the refusal so the user knows what to lower."""


@dataclass(frozen=True)
class Limit:
    """Bytes still available under one limit; `per_process`: each worker process has its own (ulimit -v)."""

    bytes: int
    name: str
    per_process: bool = False


def format_bytes(count: float) -> str:
    """A byte count for people: "512 B", "3.2 MiB", "15.3 GiB", "2.0 TiB"."""
    for unit in ("B", "KiB", "MiB", "GiB"):
        if abs(count) < 1024:
            return f"{count:.0f} {unit}" if unit == "B" else f"{count:.1f} {unit}"
        count /= 1024
    return f"{count:.1f} TiB"


def _read_int(path: Path) -> int | None:
    """The integer in a small file (/proc, /sys), or None when it is absent or not a number ("max")."""
    try:
        return int(path.read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return None


def _process_bytes() -> tuple[int, int]:
    """(address space, resident bytes) this process holds now (0, 0 where /proc/self/statm is not readable)."""
    try:
        pages = [int(x) for x in Path("/proc/self/statm").read_text().split()[:2]]
    except (OSError, ValueError):
        return 0, 0
    size = os.sysconf("SC_PAGE_SIZE")
    return pages[0] * size, pages[1] * size


def limits() -> list[Limit]:
    """What this process can still allocate under each limit that applies: physical memory, the cgroup's
    memory.max (containers) and RLIMIT_AS (`ulimit -v`), each less what is in use."""
    address_space, resident = _process_bytes()
    found = []
    try:
        found.append(Limit(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE") - resident, "physical memory"))
    except (ValueError, OSError):
        pass
    cgroup_max = _read_int(_CGROUP / "memory.max")
    if cgroup_max is not None:
        in_use = _read_int(_CGROUP / "memory.current") or resident
        found.append(Limit(cgroup_max - in_use, "the container's memory limit (cgroup memory.max)"))
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft != resource.RLIM_INFINITY:
        found.append(Limit(soft - address_space, "the address-space limit (ulimit -v)", per_process=True))
    return found


def require_memory(needs: Iterable[Need], what: str, processes: int = 1) -> None:
    """Refuse `what` in one line (`ValueError`) when its needs, times `processes` workers where the limit is
    shared, exceed a limit; the line names the largest parts and their fields, the bytes needed and available."""
    needs = [need for need in needs if need.bytes > 0]
    total = sum(need.bytes for need in needs)
    for limit in sorted(limits(), key=lambda limit: limit.bytes):  # the tightest first
        demand = total if limit.per_process else total * processes
        if demand <= limit.bytes:
            continue
        largest = sorted(needs, key=lambda need: need.bytes, reverse=True)[:3]
        parts = ", ".join(f"{need.what} {format_bytes(need.bytes)} ({need.fields})" for need in largest)
        shared = f" ({format_bytes(total)} in each of {processes} worker processes)" \
            if processes > 1 and not limit.per_process else ""
        raise ValueError(f"{what} needs about {format_bytes(demand)}{shared}, more than the "
                         f"{format_bytes(max(limit.bytes, 0))} left under {limit.name}: {parts}; lower those values")
