"""The algorithm registry: it collects the `ENTRY` each algorithm's module declares (`rilnav.agents.base.entry`)
and answers for them. The API (`rilnav.train`), the CLI, checkpoints, `compare`, the sweeps, the suite and the
reports read this table; none keeps a list of algorithm names of its own.

Adding an algorithm is one module (its config, a `train(request) -> policy` function, a policy class with
`algo`, `act`, `save` and `from_run`, and its `ENTRY`) plus its entry in `BUILTIN` below, or `register(ENTRY)`
from outside the package (docs/architecture.md shows a worked example)."""

from __future__ import annotations

from collections.abc import Callable

from rilnav.agents.base.entry import BUDGETS, DEMONSTRATION_ARGUMENTS, ONLINE_ARGUMENTS, Algorithm, Role, TrainRequest
from rilnav.agents.bc import bc, dagger
from rilnav.agents.dqn import dqfd, dqn, jsrl, sqil
from rilnav.agents.dqn.config import DQNConfig, WithDQN
from rilnav.agents.ril import advantage_weighted, ibrl_switch, parts, ril, threshold
from rilnav.agents.tabular import qtable

__all__ = ["ALGORITHMS", "Algorithm", "Role", "TrainRequest", "check_applicable", "default_learners",
           "demonstration_algorithms", "dqn_family", "get", "integrations", "integrations_with_parts", "is_dqn_family",
           "learners", "names", "online_algorithms", "register", "role", "with_role"]

BUILTIN = (dqn.ENTRY, bc.ENTRY, ril.ENTRY, qtable.ENTRY, dqfd.ENTRY, jsrl.ENTRY, sqil.ENTRY, dagger.ENTRY,
           threshold.ENTRY, advantage_weighted.ENTRY, parts.ENTRY, ibrl_switch.ENTRY)
"""The built-in algorithms in registry order: an algorithm comes after those it reuses."""

ALGORITHMS: dict[str, Algorithm] = {}


def register(algorithm: Algorithm) -> Algorithm:
    """Add an entry (after those it reuses, which must be registered already)."""
    if not isinstance(algorithm, Algorithm):
        raise ValueError(f"register takes an Algorithm entry, got {type(algorithm).__name__}")
    if algorithm.name in ALGORITHMS:
        raise ValueError(f"algorithm {algorithm.name!r} is already registered")
    missing = [name for name in algorithm.reuses if name not in ALGORITHMS]
    if missing:
        raise ValueError(f"algorithm {algorithm.name!r} reuses {', '.join(missing)}, which is not registered before it")
    if algorithm.role not in (None, Role.INTEGRATION) and algorithm.role in {a.role for a in ALGORITHMS.values()}:
        raise ValueError(f"algorithm {algorithm.name!r}: another algorithm already has the role {algorithm.role.name}")
    ALGORITHMS[algorithm.name] = algorithm
    return algorithm


for _entry in BUILTIN:
    register(_entry)


def get(name: str) -> Algorithm:
    """The entry of `name`, or a `ValueError` listing the registered names."""
    if name not in ALGORITHMS:
        raise ValueError(f"algo={name!r} is unknown: allowed {', '.join(ALGORITHMS)}")
    return ALGORITHMS[name]


def names() -> tuple[str, ...]:
    return tuple(ALGORITHMS)


def learners() -> tuple[str, ...]:
    """The algorithms that learn in any world (what `compare`, the sweeps and the suite can run)."""
    return tuple(name for name, entry in ALGORITHMS.items() if entry.any_world)


def default_learners() -> tuple[str, ...]:
    """The learners `compare`, the sweeps and the suite run when none are named (`Algorithm.by_default`)."""
    return tuple(name for name in learners() if ALGORITHMS[name].by_default)


def online_algorithms() -> tuple[str, ...]:
    return tuple(name for name, entry in ALGORITHMS.items() if entry.online)


def dqn_family() -> tuple[str, ...]:
    """The learners that train a DQN on their own env steps: their config is a `DQNConfig` or holds one as its
    `dqn` (`WithDQN`), so their runs take `Snapshots`."""
    return tuple(name for name, entry in ALGORITHMS.items() if is_dqn_family(entry))


def is_dqn_family(entry: Algorithm) -> bool:
    return issubclass(entry.config_type, (DQNConfig, WithDQN))


def integrations() -> tuple[str, ...]:
    """RIL and every other integration of an RL and an IL part (their policies hold `rl` and `il`)."""
    return tuple(name for name, entry in ALGORITHMS.items() if entry.role in (Role.RIL, Role.INTEGRATION))


def integrations_with_parts() -> tuple[str, ...]:
    """The integrations whose RL and IL parts are their own, not RIL's (they do not reuse RIL's run: RIL over
    chosen parts, the IBRL-style switch), so a comparison plays their parts and the oracle between them."""
    ril_name = role(Role.RIL)
    return tuple(name for name, entry in ALGORITHMS.items()
                 if entry.role is Role.INTEGRATION and ril_name not in entry.reuses)


def demonstration_algorithms() -> tuple[str, ...]:
    return tuple(name for name, entry in ALGORITHMS.items() if entry.demonstrations)


def role(which: Role) -> str:
    """The name of the algorithm with this role in the paper's experiments (RL, IL or RIL)."""
    found = with_role(which)
    if len(found) != 1:
        raise ValueError(f"{len(found)} registered algorithms have the role {which.name}, not one")
    return found[0]


def with_role(which: Role) -> tuple[str, ...]:
    """Every algorithm with this role, in registry order."""
    return tuple(name for name, entry in ALGORITHMS.items() if entry.role is which)


def _others(names_: tuple[str, ...]) -> str:
    return " and ".join(names_) if len(names_) <= 2 else ", ".join(names_[:-1]) + " and " + names_[-1]


def check_applicable(algo: str, given: dict[str, bool], spell: Callable[[str], str] = str) -> None:
    """Refuse an argument that does not apply to `algo` (`given`: argument name -> whether it was given).
    `spell` writes a name as the caller's user knows it (the API's `num_demos`, the CLI's `--num-demos`)."""
    entry = get(algo)
    for name, was_given in given.items():
        if not was_given:
            continue
        if name in BUDGETS and name not in entry.budgets:
            use = " or ".join(spell(b) for b in entry.budgets) or "no budget"
            raise ValueError(f"{spell(name)} does not apply to {algo} (it takes {use})")
        if name in DEMONSTRATION_ARGUMENTS and not entry.demonstrations:
            raise ValueError(f"{spell(name)} does not apply to {algo} (only to {_others(demonstration_algorithms())})")
        if name in ONLINE_ARGUMENTS and not entry.online:
            raise ValueError(f"{spell(name)} does not apply to {algo} (only to {_others(online_algorithms())})")
        option_owners = tuple(n for n in names() if name in ALGORITHMS[n].options)
        if option_owners and name not in entry.options:
            raise ValueError(f"{spell(name)} does not apply to {algo} (only to {_others(option_owners)})")


def applies_to(argument: str) -> tuple[str, ...]:
    """The algorithms an argument of `rilnav train` applies to (for its help text)."""
    if argument in BUDGETS:
        return tuple(name for name, entry in ALGORITHMS.items() if argument in entry.budgets)
    if argument in DEMONSTRATION_ARGUMENTS:
        return demonstration_algorithms()
    if argument in ONLINE_ARGUMENTS:
        return online_algorithms()
    return tuple(name for name, entry in ALGORITHMS.items() if argument in entry.options)


RL, IL, RIL = (role(which) for which in (Role.RL, Role.IL, Role.RIL))
"""The names of the paper's RL and IL modules and of its system (the entries' roles), for the experiments."""


def markdown_table() -> str:
    """The registered algorithms as a Markdown table (the README holds it; a test keeps the two equal)."""
    rows = ["| `rilnav train` | in tables | what it is | learns from | budgets |", "|---|---|---|---|---|"]
    for name, entry in ALGORITHMS.items():
        sources = [source for source, used in (("interaction", entry.online), ("demonstrations", entry.demonstrations),
                                               ("expert labels", entry.labels)) if used]
        if entry.reuses:
            sources.append(f"reuses {', '.join(f'`{part}`' for part in entry.reuses)}")
        where = "" if entry.any_world else " (not in `compare`)"
        where += "" if entry.by_default or not entry.any_world else " (in `compare` when named: `--algos`)"
        rows.append(f"| `{name}` | {entry.label} | {entry.summary}{where} | {', '.join(sources) or 'interaction'} | "
                    f"{', '.join(entry.budgets) or '-'} |")
    return "\n".join(rows)
