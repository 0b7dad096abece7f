"""A team written in a TOML file (``coopfg compare --team FILE``), checked field by field.

Example (docs/teams.md)::

    comm_drop = 0.1                 # a broadcast is lost with this probability

    [[agent]]
    name = "A1"
    path = "a1-rectangle"           # circle, rectangle, donut, a1-rectangle, random, static, cv
    fix = "every"                   # every, periodic, random, never
    fix_std = 1.0                   # m
    speed = 1.0                     # m/s

    [[agent]]
    name = "A2"
    fix = "random"
    fix_probability = 0.1           # per epoch ("periodic": fix_period = 10)
    fix_std = 5.0

    [ranging]                       # defaults of every link
    topology = "all"                # all, ring, star, chain (or only [[ranging.link]])
    direction = "mutual"            # mutual: both ends fuse the range; one-way: its source
    every = 1                       # a range every k epochs
    drop = 0.0                      # probability a range is lost
    max_range = 1e9                 # m: no range beyond this true distance

    [[ranging.link]]                # explicit links (with or without a topology)
    from = "A2"                     # measures the range
    to = "A1"
    direction = "one-way"

A bad file ends in one line: the file, the field (``agent[2].fix``) or the TOML line, and
what is allowed.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from coopfg.config import ConfigError, ScenarioConfig
from coopfg.simulation.team import (
    DIRECTIONS,
    FIX_SCHEDULES,
    MAX_AGENTS,
    TEAM_PATHS,
    TOPOLOGIES,
    AgentSpec,
    LinkSpec,
    TeamSpec,
    check_number,
    topology_pairs,
)

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]


class TeamFileError(ValueError):
    """A team file that cannot be used: ``str()`` is the one line to print."""


def _number(where: str, v: Any, lo: float, hi: float, *, integer: bool = False,
            lo_open: bool = False, hi_open: bool = False) -> float:  # fmt: skip
    """``v`` if it is a number in the range (the specs' own check), else TeamFileError."""
    try:
        check_number(where, v, lo, hi, integer=integer, lo_open=lo_open, hi_open=hi_open)
    except ConfigError as err:
        raise TeamFileError(str(err)) from None
    return v


def _choice(where: str, v: Any, choices) -> str:
    if v not in choices:
        raise TeamFileError(f"{where}: must be one of {', '.join(choices)} (got {v!r})")
    return v


def _keys(where: str, table: Any, allowed: set[str]) -> dict:
    if not isinstance(table, dict):
        raise TeamFileError(f"{where}: must be a table (got {table!r})")
    unknown = sorted(set(table) - allowed)
    if unknown:
        known = ", ".join(sorted(allowed))
        raise TeamFileError(f"{where}.{unknown[0]}: unknown field; known: {known}")
    return table


AGENT_FIELDS = {"name", "path", "fix", "fix_period", "fix_probability", "fix_std", "speed"}
LINK_FIELDS = {"from", "to", "direction", "every", "drop", "max_range"}
RANGING_FIELDS = {"topology", "direction", "every", "drop", "max_range", "link"}


def team_from_dict(doc: dict, config: ScenarioConfig) -> TeamSpec:
    """The team of a parsed TOML document; TeamFileError names the bad field."""
    _keys("team", doc, {"comm_drop", "agent", "ranging"})
    raw = doc.get("agent")
    if not isinstance(raw, list) or not 2 <= len(raw) <= MAX_AGENTS:
        raise TeamFileError(f"agent: a team has 2 to {MAX_AGENTS} [[agent]] tables "
                            f"(got {len(raw) if isinstance(raw, list) else 0})")  # fmt: skip
    agents = []
    for i, t in enumerate(raw, start=1):
        w = f"agent[{i}]"
        _keys(w, t, AGENT_FIELDS)
        name = t.get("name")
        if not isinstance(name, str) or not name.strip() or "," in name:
            raise TeamFileError(f"{w}.name: must be a non-empty name without commas (got {name!r})")
        if name in ("anchors", "others", "team"):
            raise TeamFileError(f"{w}.name: {name!r} names a group of the report; choose "
                                "another")  # fmt: skip
        if name in {a.name for a in agents}:
            raise TeamFileError(f"{w}.name: every agent needs its own name ({name!r} is taken)")
        agents.append(AgentSpec(
            name=name,
            path=_choice(f"{w}.path", t.get("path", config.path if config.path != "random"
                                              else "random"), TEAM_PATHS),
            fix=_choice(f"{w}.fix", t.get("fix", "random"), FIX_SCHEDULES),
            fix_period=int(_number(f"{w}.fix_period", t.get("fix_period", config.a2_fix_interval),
                                   1, 1_000_000, integer=True)),
            fix_probability=float(_number(f"{w}.fix_probability",
                                          t.get("fix_probability", 1.0 / config.a2_fix_interval),
                                          0, 1, lo_open=True)),
            fix_std=float(_number(f"{w}.fix_std", t.get("fix_std", config.a2_fix_std), 0,
                                  10_000)),  # 0 as the options allow: the model's std floor
            speed=float(_number(f"{w}.speed", t.get("speed", config.a2_speed), 0, 100)),
        ))  # fmt: skip
    index = {a.name: i for i, a in enumerate(agents)}
    rng = _keys("ranging", doc.get("ranging", {}), RANGING_FIELDS)

    def link_settings(w: str, t: dict, base: dict) -> dict:
        out = dict(base)
        if "direction" in t:
            out["mutual"] = _choice(f"{w}.direction", t["direction"], DIRECTIONS) == "mutual"
        if "every" in t:
            out["every"] = int(_number(f"{w}.every", t["every"], 1, 1_000_000, integer=True))
        if "drop" in t:
            out["drop"] = float(_number(f"{w}.drop", t["drop"], 0, 1, hi_open=True))
        if "max_range" in t:
            out["max_range"] = float(_number(f"{w}.max_range", t["max_range"], 0, math.inf,
                                             lo_open=True))  # fmt: skip
        return out

    base = link_settings("ranging", rng, {"mutual": True, "every": 1, "drop": 0.0,
                                          "max_range": math.inf})  # fmt: skip
    links: dict[frozenset, LinkSpec] = {}
    if "topology" in rng:
        for s, t in topology_pairs(len(agents), _choice("ranging.topology", rng["topology"],
                                                        TOPOLOGIES)):  # fmt: skip
            links[frozenset((s, t))] = LinkSpec(s, t, **base)
    explicit = rng.get("link", [])
    if not isinstance(explicit, list):
        raise TeamFileError("ranging.link: must be a list of [[ranging.link]] tables")
    for i, t in enumerate(explicit, start=1):
        w = f"ranging.link[{i}]"
        _keys(w, t, LINK_FIELDS)
        ends = []
        for end in ("from", "to"):
            if t.get(end) not in index:
                raise TeamFileError(f"{w}.{end}: must name an agent of the team "
                                    f"({', '.join(index)}) (got {t.get(end)!r})")  # fmt: skip
            ends.append(index[t[end]])
        if ends[0] == ends[1]:
            raise TeamFileError(f"{w}: a link joins two different agents (got {t['from']!r} twice)")
        links[frozenset(ends)] = LinkSpec(ends[0], ends[1], **link_settings(w, t, base))
    if not links:
        raise TeamFileError("ranging: the team has no link; give ranging.topology or "
                            "[[ranging.link]] tables")  # fmt: skip
    comm = float(_number("comm_drop", doc.get("comm_drop", 0.0), 0, 1))
    return TeamSpec(tuple(agents), tuple(links.values()), comm)


def read_team_file(path: Path, config: ScenarioConfig) -> TeamSpec:
    """The team of a TOML file; TeamFileError (one line naming the file) otherwise."""
    path = Path(path)
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise TeamFileError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise TeamFileError(f"{path}: is a folder, not a team file") from None
    except UnicodeDecodeError as err:
        line = path.read_bytes()[: err.start].count(b"\n") + 1
        raise TeamFileError(f"{path}: line {line}: not UTF-8 text") from None
    except tomllib.TOMLDecodeError as err:
        raise TeamFileError(f"{path}: not valid TOML: {err}") from None
    except OSError as err:
        raise TeamFileError(f"{path}: cannot be read ({err.strerror})") from None
    try:
        return team_from_dict(doc, config)
    except TeamFileError as err:
        raise TeamFileError(f"{path}: {err}") from None
