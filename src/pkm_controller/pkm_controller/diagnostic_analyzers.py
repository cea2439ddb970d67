"""The diagnostic aggregator's logic, ROS-free (standard library only; the node is nodes/aggregator_node.py).

It behaves as ROS 2 Jazzy's diagnostic_aggregator (which is not available as a wheel) for the
configuration it reads, the names it publishes and the levels it computes:

- Configuration: the mapping under `analyzers: ros__parameters:` of diagnostic_aggregator's YAML:
  `path` (the base path, e.g. `PKM` -> `/PKM`), `pub_rate` (Hz, default 1), `other_as_errors`,
  `history_depth`, `critical`, and one entry per analyzer with a `type`:
  `diagnostic_aggregator/GenericAnalyzer` (keys `path`, `startswith`, `contains`, `name`,
  `expected`, `regex`, `remove_prefix`, `find_and_remove_prefix`, `timeout` default 5 s,
  `num_items`, `discard_stale`), `diagnostic_aggregator/AnalyzerGroup` (`path`, `analyzers`),
  `diagnostic_aggregator/DiscardAnalyzer` (matches like a GenericAnalyzer, reports nothing) and
  `diagnostic_aggregator/IgnoreAnalyzer` (matches nothing). The `diagnostic_aggregator/` prefix
  may be left out.
- Names: an item of a GenericAnalyzer at path `/PKM/Controller` is `/PKM/Controller/<status name>`,
  with each '/' of the status name made a space, then a `remove_prefix` removed from the start of
  the last segment, then a leading ':' and leading spaces (so `pkm_controller: control loop` with
  remove_prefix `pkm_controller` becomes `/PKM/Controller/control loop`). Each analyzer also
  reports its own item at its path (`/PKM/Controller`), the base path has one (`/PKM`), and items
  no analyzer matched go under `/PKM/Other` (timeout 5 s, dropped once stale).
- Levels: an item silent for longer than its analyzer's `timeout` (s, > 0) is STALE (3). An
  analyzer's own item has the worst level of its items, except that stale items make it ERROR
  while any item is not stale, and STALE only when all are (or when it has no items yet). A
  group's item follows the same rule over its analyzers' items. The top-level state is the worst
  level of everything published, ERROR when nothing is published, and again ERROR rather than
  STALE unless everything is stale (diagnostic_aggregator's rule: a stale item counts as an
  error until the whole tree is stale).

Deliberate differences, each small: a stale item's message says how long it has been silent and
what to check (diagnostic_aggregator keeps the last message as it was); the top-level state's
message names the worst items (diagnostic_aggregator leaves it empty); `name` and `expected`
match exact names as diagnostic_aggregator's documentation says (its Jazzy code reads neither
for matching); an analyzer that cannot be built is reported as a STALE item at
`<base path>/<entry>` whose message says why, as diagnostic_aggregator does, and the rest runs.

Times are seconds on any monotonic clock, passed in by the caller, so that tests control them.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

OK = 0
WARN = 1
ERROR = 2
STALE = 3
LEVEL_MESSAGES = {OK: "OK", WARN: "Warning", ERROR: "Error", STALE: "Stale"}
"""The messages diagnostic_aggregator gives its analyzers' own items, by level."""

DEFAULT_TIMEOUT_S = 5.0
OTHER_TIMEOUT_S = 5.0
TYPE_PREFIX = "diagnostic_aggregator/"
ANALYZER_TYPES = ("GenericAnalyzer", "AnalyzerGroup", "DiscardAnalyzer", "IgnoreAnalyzer")


class AnalyzerConfigError(ValueError):
    """An analyzer entry that cannot be used; the message names the entry and the problem."""


@dataclass(frozen=True)
class Status:
    """One diagnostic_msgs/DiagnosticStatus as plain data (level 0..3)."""

    name: str
    level: int
    message: str = ""
    hardware_id: str = ""
    values: tuple[tuple[str, str], ...] = ()


@dataclass
class _Item:
    status: Status
    updated_s: float


def output_name(status_name: str) -> str:
    """A status name as one path segment: every '/' becomes a space."""
    return status_name.replace("/", " ")


def remove_leading_prefix(full_name: str, prefix: str) -> str:
    """Remove `prefix` from the start of the last path segment of `full_name`, then a leading
    ':' and any leading spaces of that segment ("/PKM/Plant/pkm_plant: axes", "pkm_plant" ->
    "/PKM/Plant/axes")."""
    if not prefix:
        return full_name
    head, _, last = full_name.rpartition("/")
    if last.startswith(prefix):
        last = last[len(prefix):]
        if last.startswith(":"):
            last = last[1:]
        last = last.lstrip(" ")
    return f"{head}/{last}"


def clamp_level(level: int) -> int:
    """A received level as one of OK, WARN, ERROR, STALE (anything else is ERROR, as
    diagnostic_aggregator treats an unknown level)."""
    return level if level in LEVEL_MESSAGES else ERROR


def rolled_up_level(levels: Sequence[int], *, empty: int = STALE) -> int:
    """The level of an item that stands for `levels`: the worst, but ERROR rather than STALE
    while any of them is not stale; `empty` when there are none."""
    if not levels:
        return empty
    worst = max(levels)
    if worst == STALE and min(levels) < STALE:
        return ERROR
    return worst


def toplevel_level(levels: Sequence[int]) -> int:
    """diagnostic_aggregator's /diagnostics_toplevel_state level over every published item:
    ERROR when there is none, else the worst, but ERROR rather than STALE unless all are stale."""
    return rolled_up_level(levels, empty=ERROR)


def _strings(entry: str, key: str, value: object) -> tuple[str, ...]:
    if isinstance(value, str):
        return (value,)
    if isinstance(value, list | tuple) and all(isinstance(v, str) for v in value):
        return tuple(value)
    raise AnalyzerConfigError(f"analyzer '{entry}': '{key}' must be a string or a list of strings, "
                              f"not {value!r}")


def _number(entry: str, key: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise AnalyzerConfigError(f"analyzer '{entry}': '{key}' must be a finite number, not {value!r}")
    return float(value)


def _type_name(entry: str, value: object) -> str:
    if not isinstance(value, str) or not value:
        raise AnalyzerConfigError(f"analyzer '{entry}': 'type' must be one of "
                                  f"{', '.join(TYPE_PREFIX + t for t in ANALYZER_TYPES)}, not {value!r}")
    short = value.removeprefix(TYPE_PREFIX)
    if short not in ANALYZER_TYPES:
        raise AnalyzerConfigError(f"analyzer '{entry}': unknown type '{value}' (supported: "
                                  f"{', '.join(TYPE_PREFIX + t for t in ANALYZER_TYPES)})")
    return short


def _path(entry: str, value: object) -> str:
    if not isinstance(value, str) or not value.strip("/ "):
        raise AnalyzerConfigError(f"analyzer '{entry}': 'path' must be a non-empty string, not {value!r}")
    return value.strip("/")


class GenericAnalyzer:
    """Groups the statuses whose names match, under `<parent path>/<path>`."""

    MATCH_KEYS = ("startswith", "contains", "name", "expected", "regex", "find_and_remove_prefix")
    KEYS = (*MATCH_KEYS, "type", "path", "remove_prefix", "timeout", "num_items", "discard_stale")

    def __init__(self, entry: str, config: Mapping[str, object], parent_path: str, now_s: float,
                 *, discard: bool = False) -> None:
        unknown = sorted(set(config) - set(self.KEYS))
        if unknown:
            raise AnalyzerConfigError(f"analyzer '{entry}': unknown key(s) {', '.join(unknown)} "
                                      f"(known: {', '.join(self.KEYS)})")
        if "path" not in config:
            raise AnalyzerConfigError(f"analyzer '{entry}': 'path' is required (its items go under it)")
        self.entry = entry
        self.nice_name = _path(entry, config["path"])
        self.path = f"{parent_path}/{self.nice_name}"
        self.discard = discard
        lists = {key: _strings(entry, key, config[key]) for key in (*self.MATCH_KEYS, "remove_prefix")
                 if key in config}
        self.startswith = lists.get("startswith", ()) + lists.get("find_and_remove_prefix", ())
        self.contains = lists.get("contains", ())
        self.names = lists.get("name", ())
        self.expected = lists.get("expected", ())
        self.prefixes = lists.get("remove_prefix", ()) + lists.get("find_and_remove_prefix", ())
        try:
            self.regexes = tuple(re.compile(r) for r in lists.get("regex", ()))
        except re.error as error:
            raise AnalyzerConfigError(f"analyzer '{entry}': bad regex: {error}") from None
        if not (self.startswith or self.contains or self.names or self.expected or self.regexes):
            raise AnalyzerConfigError(f"analyzer '{entry}': nothing to match: give at least one of "
                                      f"{', '.join(self.MATCH_KEYS)}")
        self.timeout_s = _number(entry, "timeout", config.get("timeout", DEFAULT_TIMEOUT_S))
        num_items = config.get("num_items", -1)
        if isinstance(num_items, bool) or not isinstance(num_items, int):
            raise AnalyzerConfigError(f"analyzer '{entry}': 'num_items' must be an integer, "
                                      f"not {num_items!r}")
        self.num_items = num_items
        discard_stale = config.get("discard_stale", False)
        if not isinstance(discard_stale, bool):
            raise AnalyzerConfigError(f"analyzer '{entry}': 'discard_stale' must be true or false, "
                                      f"not {discard_stale!r}")
        # As diagnostic_aggregator: discarding needs a timeout.
        self.discard_stale = discard_stale and self.timeout_s > 0
        self.items: dict[str, _Item] = {}
        for name in self.expected:  # present from the start, STALE and "Missing" until seen
            self.items[name] = _Item(Status(name, STALE, "Missing"), now_s)

    def match(self, name: str) -> bool:
        return (name in self.names or name in self.expected
                or any(name.startswith(s) for s in self.startswith)
                or any(c in name for c in self.contains)
                or any(r.fullmatch(name) for r in self.regexes))

    def analyze(self, status: Status, now_s: float) -> bool:
        if not self.discard:
            self.items[status.name] = _Item(status, now_s)
        return True

    def _is_stale(self, item: _Item, now_s: float) -> bool:
        return self.timeout_s > 0 and now_s - item.updated_s > self.timeout_s

    def _item_name(self, status_name: str) -> str:
        name = f"{self.path}/{output_name(status_name)}"
        for prefix in self.prefixes:
            name = remove_leading_prefix(name, output_name(prefix))
        return name

    def report(self, now_s: float) -> list[Status]:
        if self.discard:
            return []
        children: list[Status] = []
        summary: list[tuple[str, str]] = []
        for name in sorted(self.items):
            item = self.items[name]
            stale = self._is_stale(item, now_s)
            if stale and self.discard_stale and name not in self.expected:
                del self.items[name]
                continue
            status = item.status
            message = status.message
            if stale:
                age = now_s - item.updated_s
                node = status.name.split(":", 1)[0] if ":" in status.name else ""
                check = f"is node '{node}' running?" if node else "is its source running?"
                message = (f"no update for {age:.1f} s (timeout {self.timeout_s:g} s): {check} "
                           f"last message: {status.message or '-'}")
            children.append(Status(self._item_name(status.name), STALE if stale else status.level,
                                   message, status.hardware_id, status.values))
            summary.append((status.name, message))
        level = rolled_up_level([c.level for c in children])
        if not children and self.discard_stale:
            level = OK  # nothing left after discarding: absence is not a problem here
        message = LEVEL_MESSAGES[level]
        if self.num_items == 0 and not self.items:
            level, message = OK, LEVEL_MESSAGES[OK]
        elif self.num_items > 0 and len(self.items) != self.num_items:
            level = max(level, ERROR)
            message = (f"Expected {self.num_items}, found {len(self.items)}" if self.items
                       else f"No items found, expected {self.num_items}")
        return [Status(self.path, level, message, "", tuple(summary)), *children]


class IgnoreAnalyzer:
    """Matches nothing (its statuses go to another analyzer or to Other)."""

    def __init__(self, entry: str, parent_path: str) -> None:
        self.entry = entry
        self.nice_name = entry
        self.path = f"{parent_path}/{entry}"

    def match(self, name: str) -> bool:
        return False

    def analyze(self, status: Status, now_s: float) -> bool:
        return False

    def report(self, now_s: float) -> list[Status]:
        return []


class AnalyzerGroup:
    """Analyzers under one path; reports their items and its own (the worst of theirs)."""

    KEYS = ("type", "path", "analyzers")

    def __init__(self, entries: Mapping[str, object], path: str, now_s: float,
                 problems: list[str], *, header: bool = True) -> None:
        self.path = path
        self.nice_name = path.rsplit("/", 1)[-1]
        self.header = header
        self.analyzers: list[GenericAnalyzer | AnalyzerGroup | IgnoreAnalyzer] = []
        self.failed: list[Status] = []  # entries that could not be built: STALE, with the reason
        for entry, config in entries.items():
            try:
                self.analyzers.append(_build(entry, config, path, now_s, problems))
            except AnalyzerConfigError as error:
                problems.append(str(error))
                self.failed.append(Status(f"{path}/{entry}", STALE, f"analyzer not loaded: {error}"))

    def match(self, name: str) -> bool:
        return any(a.match(name) for a in self.analyzers)

    def analyze(self, status: Status, now_s: float) -> bool:
        analyzed = False
        for analyzer in self.analyzers:
            if analyzer.match(status.name):
                analyzed = analyzer.analyze(status, now_s) or analyzed
        return analyzed

    def report(self, now_s: float) -> list[Status]:
        out: list[Status] = []
        summary: list[tuple[str, str]] = []
        levels: list[int] = []
        for analyzer in self.analyzers:
            reported = analyzer.report(now_s)
            out.extend(reported)
            own = next((s for s in reported if s.name == analyzer.path), None)
            if own is not None:
                summary.append((analyzer.nice_name, own.message))
                levels.append(own.level)
        if not self.analyzers:
            own_level, own_message = ERROR, "No analyzers"
        else:
            own_level = rolled_up_level(levels, empty=OK)
            own_message = LEVEL_MESSAGES[own_level]
        if self.header and self.path:
            out.append(Status(self.path, own_level, own_message, "", tuple(summary)))
        out.extend(self.failed)
        return out


def _build(entry: str, config: object, parent_path: str, now_s: float,
           problems: list[str]) -> GenericAnalyzer | AnalyzerGroup | IgnoreAnalyzer:
    if not isinstance(config, Mapping):
        raise AnalyzerConfigError(f"analyzer '{entry}': expected a mapping with 'type' and 'path', "
                                  f"not {config!r}")
    kind = _type_name(entry, config.get("type"))
    if kind == "IgnoreAnalyzer":
        return IgnoreAnalyzer(entry, parent_path)
    if kind == "AnalyzerGroup":
        unknown = sorted(set(config) - set(AnalyzerGroup.KEYS))
        if unknown:
            raise AnalyzerConfigError(f"analyzer '{entry}': unknown key(s) {', '.join(unknown)} "
                                      f"(known: {', '.join(AnalyzerGroup.KEYS)})")
        children = config.get("analyzers")
        if not isinstance(children, Mapping) or not children:
            raise AnalyzerConfigError(f"analyzer group '{entry}': 'analyzers' must be a non-empty mapping")
        if "path" not in config:
            raise AnalyzerConfigError(f"analyzer group '{entry}': 'path' is required")
        path = f"{parent_path}/{_path(entry, config['path'])}"
        return AnalyzerGroup(children, path, now_s, problems)
    return GenericAnalyzer(entry, config, parent_path, now_s, discard=kind == "DiscardAnalyzer")


@dataclass
class AggregatorConfig:
    """The aggregator's own settings (the non-analyzer keys of the configuration)."""

    base_path: str = ""
    pub_rate_hz: float = 1.0
    other_as_errors: bool = False
    history_depth: int = 1000
    critical: bool = False


_SETTINGS = ("path", "pub_rate", "other_as_errors", "history_depth", "critical", "base_path")


def parse_settings(parameters: Mapping[str, object]) -> AggregatorConfig:
    """The settings of `analyzers: ros__parameters:`; raises AnalyzerConfigError on a bad value."""
    config = AggregatorConfig()
    path = parameters.get("path", parameters.get("base_path", ""))
    if not isinstance(path, str):
        raise AnalyzerConfigError(f"'path' must be a string, not {path!r}")
    config.base_path = f"/{path.strip('/')}" if path.strip("/") else ""
    rate = parameters.get("pub_rate", 1.0)
    if isinstance(rate, bool) or not isinstance(rate, int | float) or not (math.isfinite(rate) and rate > 0):
        raise AnalyzerConfigError(f"'pub_rate' must be a positive number of Hz, not {rate!r}")
    config.pub_rate_hz = float(rate)
    depth = parameters.get("history_depth", 1000)
    if isinstance(depth, bool) or not isinstance(depth, int) or depth < 1:
        raise AnalyzerConfigError(f"'history_depth' must be a positive integer, not {depth!r}")
    config.history_depth = depth
    for key in ("other_as_errors", "critical"):
        value = parameters.get(key, False)
        if not isinstance(value, bool):
            raise AnalyzerConfigError(f"'{key}' must be true or false, not {value!r}")
        setattr(config, key, value)
    return config


@dataclass
class Report:
    """One publication: the /diagnostics_agg statuses and the /diagnostics_toplevel_state one."""

    statuses: list[Status]
    toplevel: Status
    other_names: list[str] = field(default_factory=list)


class Aggregator:
    """Feed it every received DiagnosticStatus with add(); report() gives what to publish.

    `parameters` is the mapping under `analyzers: ros__parameters:`. Settings with bad values
    raise AnalyzerConfigError; an analyzer entry that cannot be built is reported (see
    `problems` and the STALE item it leaves) and the others run."""

    def __init__(self, parameters: Mapping[str, object], now_s: float) -> None:
        if not isinstance(parameters, Mapping):
            raise AnalyzerConfigError(f"the configuration must be a mapping, not {parameters!r}")
        self.config = parse_settings(parameters)
        self.problems: list[str] = []
        entries = {k: v for k, v in parameters.items() if k not in _SETTINGS}
        self.root = AnalyzerGroup(entries, self.config.base_path, now_s, self.problems,
                                  header=bool(self.config.base_path))
        self.other = GenericAnalyzer("Other", {"path": "Other", "regex": [".*"], "timeout": OTHER_TIMEOUT_S,
                                               "discard_stale": True}, self.config.base_path, now_s)
        self.last_toplevel = STALE

    def add(self, statuses: Iterable[Status], now_s: float) -> Status | None:
        """Route statuses to the analyzers that match them (all of them), the rest to Other.
        With `critical`, returns the top-level status to publish at once when one of them is a
        new ERROR (diagnostic_aggregator's toplevel_state_critical), else None."""
        critical: Status | None = None
        for raw in statuses:
            status = Status(raw.name, clamp_level(raw.level), raw.message, raw.hardware_id, tuple(raw.values))
            if self.config.critical and status.level == ERROR and self.last_toplevel != ERROR:
                critical = Status("toplevel_state_critical", ERROR, f"{status.name}: {status.message}")
                self.last_toplevel = ERROR
            if not (self.root.match(status.name) and self.root.analyze(status, now_s)):
                self.other.analyze(status, now_s)
        return critical

    def report(self, now_s: float) -> Report:
        statuses = self.root.report(now_s)
        other = self.other.report(now_s)
        other_names = [s.name for s in other[1:]]
        if len(other) > 1:
            if self.config.other_as_errors:
                head = other[0]
                other[0] = Status(head.name, ERROR, 'Unanalyzed items found in "Other"', "", head.values)
            statuses.extend(other)
        level = toplevel_level([s.level for s in statuses])
        self.last_toplevel = level
        return Report(statuses, Status("toplevel_state", level, _toplevel_message(statuses, level)),
                      other_names)


def _toplevel_message(statuses: Sequence[Status], level: int) -> str:
    if not statuses:
        return "Error: no diagnostics received (is any node publishing /diagnostics?)"
    if level == OK:
        return "OK"
    groups = {s.name.rsplit("/", 1)[0] for s in statuses}
    top = max(s.level for s in statuses)
    # The leaves at the worst level (the analyzers' own items only when there is no such leaf).
    worst = [s for s in statuses if s.level == top and s.name not in groups]
    if not worst:
        worst = [s for s in statuses if s.level == top]
    shown = "; ".join(f"{s.name}: {s.message}" for s in worst[:3])
    more = f" (+{len(worst) - 3} more)" if len(worst) > 3 else ""
    return f"{LEVEL_MESSAGES[level]}: {shown}{more}"
