"""Hyper-parameters set from outside the code: `rilnav train ALGO --set KEY=VALUE` and a world file's `[algorithm]`
table (docs/cli.md, "Hyper-parameters"), both checked against the algorithms' configs.

A key is `FIELD` (a field of the algorithm's own config: `--set gamma=0.99` for `rl`) or `SECTION.FIELD`, where a
section is a kind of part (`dqn`, `bc`, `gate`: every config of that kind inside a learner's config, the learner's
own included) or an algorithm's name (`ril.dagger_rounds`). A world file's table holds the same keys as
sub-tables (`[algorithm.dqn]`, `[algorithm.ril]`). An unknown section or field, or a value of the wrong type, is a
`ValueError` naming it and what is allowed, raised before anything runs."""

from __future__ import annotations

import dataclasses
import tomllib
from collections.abc import Iterable
from dataclasses import dataclass, field, fields, is_dataclass, replace
from typing import Any

SECTION_ATTRIBUTE = "section"
"""A config class's kind of part (`DQNConfig.section == "dqn"`): the section whose keys apply to it."""


def sections(config_types: Iterable[type]) -> dict[str, type]:
    """The kinds of part found in these configs (their nested dataclasses, recursively): section -> config type."""
    found: dict[str, type] = {}

    def visit(kind: type) -> None:
        name = getattr(kind, SECTION_ATTRIBUTE, None)
        if name is not None:
            found.setdefault(name, kind)
        for item in fields(kind):
            default = item.default_factory() if item.default_factory is not dataclasses.MISSING else item.default
            if is_dataclass(default):
                visit(type(default))

    for kind in config_types:
        visit(kind)
    return found


def parse_value(text: str) -> Any:
    """A value as TOML writes it (`0.99`, `[64, 64]`, `true`, `"mse"`), or the text itself where it is not TOML
    (`cross_entropy`)."""
    try:
        return tomllib.loads(f"value = {text}")["value"]
    except tomllib.TOMLDecodeError:
        return text


@dataclass(frozen=True)
class Overrides:
    """Section or algorithm name -> {field: value}, checked against the configs when made (`check`)."""

    tables: dict[str, dict[str, Any]] = field(default_factory=dict)
    source: str = "--set"
    """Where they come from, for the messages: "--set", or a world file's `[algorithm]`."""

    @classmethod
    def from_settings(cls, settings: Iterable[str], algo: str | None) -> Overrides:
        """`--set KEY=VALUE` items; a bare FIELD belongs to `algo`'s own config (None: every key needs its
        section, as where several learners train)."""
        tables: dict[str, dict[str, Any]] = {}
        for item in settings:
            key, equals, text = item.partition("=")
            key = key.strip()
            if not equals or not key or any(not part for part in key.split(".")):
                raise ValueError(f"--set {item!r} must be KEY=VALUE (e.g. --set gamma=0.99, --set dqn.hidden=[64,64])")
            section, _, name = key.rpartition(".")
            if "." in section:
                raise ValueError(f"--set {key}: a key is FIELD or SECTION.FIELD, not {key}")
            if not section and algo is None:
                raise ValueError(f"--set {key}: name its section (dqn.{key}, bc.{key}, or a learner's name): "
                                 "several learners train here")
            tables.setdefault(section or algo, {})[name] = parse_value(text.strip())
        return cls(tables, "--set")

    @classmethod
    def from_table(cls, table: Any, source: str) -> Overrides:
        """A world file's `[algorithm]` table: sub-tables by section (`[algorithm.dqn]`)."""
        if not isinstance(table, dict) or not all(isinstance(value, dict) for value in table.values()):
            raise ValueError(f"{source}: [algorithm] must hold tables by section, e.g. [algorithm.dqn] gamma = 0.99")
        return cls({section: dict(values) for section, values in table.items()}, source)

    def __bool__(self) -> bool:
        return any(self.tables.values())

    def merged(self, other: Overrides) -> Overrides:
        """These, with `other`'s values winning (the command line's over a world file's)."""
        tables = {section: dict(values) for section, values in self.tables.items()}
        for section, values in other.tables.items():
            tables.setdefault(section, {}).update(values)
        return Overrides(tables, other.source)

    def check(self, config_types: dict[str, type]) -> None:
        """Refuse a section that is neither a kind of part nor an algorithm of `config_types` (algorithm name ->
        its config type), or a field its config does not have, naming what is allowed."""
        kinds = sections(config_types.values())
        for section, values in self.tables.items():
            kind = config_types.get(section) or kinds.get(section)
            if kind is None:
                raise ValueError(f"{self.source}: unknown section {section!r}: allowed "
                                 f"{', '.join([*sorted(kinds), *config_types])}")
            allowed = [item.name for item in fields(kind)]
            for name, value in values.items():
                if name not in allowed:
                    raise ValueError(f"{self.source}: {section}.{name} is not a field of {kind.__name__}: allowed "
                                     f"{', '.join(allowed)}")
                if is_dataclass(getattr(kind(), name)):
                    raise ValueError(f"{self.source}: {section}.{name} is a part: set its fields ({name}.FIELD)")

    def apply(self, algo: str, config: Any) -> Any:
        """`config` (algorithm `algo`'s) with every matching section's values: those of its own name at its top,
        and those of each kind of part wherever that kind is in it (itself included). A bad value is the config's
        own `ValueError`, prefixed with where it came from."""
        try:
            return self._apply(config, self.tables.get(algo, {}))
        except (ValueError, TypeError) as error:
            raise ValueError(f"{self.source}: {error}") from None

    def _apply(self, config: Any, own: dict[str, Any]) -> Any:
        changes = {}
        for item in fields(config):
            value = getattr(config, item.name)
            if is_dataclass(value):
                changed = self._apply(value, {})
                if changed is not value:
                    changes[item.name] = changed
        values = {**self.tables.get(getattr(config, SECTION_ATTRIBUTE, None) or "", {}), **own}
        for name in values:
            if is_dataclass(getattr(config, name, None)):
                raise ValueError(f"{name} is a part of {type(config).__name__}: set its fields ({name}.FIELD)")
        changes.update({name: tuple(value) if isinstance(value, list) else value for name, value in values.items()})
        return replace(config, **changes) if changes else config
