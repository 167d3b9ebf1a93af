"""What a sweep runs: ``--set PATH=V1,V2,...`` parsed and checked against the typed settings,
and the grid of runs (settings x setups x blocks x seeds), each with a stable name.

A path is dotted, into one of three sections: ``sim`` (``RigSettings``, the session config's
key for the rig), ``episode`` (``EpisodeSettings``) and ``learner`` (``LearnerConfig``). Values
are JSON where they parse as JSON (``0.9``, ``true``, ``[0.15, 0.03]``), strings otherwise, and
are validated by the settings' own models, so a sweep refuses what a session would refuse,
before anything runs. ``learner.horizon`` follows ``episode.horizon`` and ``learner.seed`` is
the run's seed, so neither can be set.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import re
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

from pydantic import BaseModel, TypeAdapter, ValidationError

from learner import LearnerConfig

from ..pilco_rig import default_learner_config
from ..robot.config import EpisodeSettings, RigSettings

T = TypeVar("T")

SECTIONS: dict[str, type] = {
    "sim": RigSettings,
    "episode": EpisodeSettings,
    "learner": LearnerConfig,
}
FIXED = {
    "learner.horizon": "it follows episode.horizon (set that instead)",
    "learner.seed": "it is the run's seed (--seeds)",
}


class SettingError(ValueError):
    """A ``--set`` that names no setting or gives a value the setting refuses."""


def split_values(text: str) -> list[str]:
    """``"0,0.9,[1,2]"`` -> ``["0", "0.9", "[1,2]"]``: commas inside brackets stay."""
    out, depth, cur = [], 0, ""
    for ch in text:
        depth += ch in "[({"
        depth -= ch in "])}"
        if ch == "," and depth == 0:
            out.append(cur)
            cur = ""
        else:
            cur += ch
    out.append(cur)
    return [v.strip() for v in out]


def _value(text: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def _is_group(model: Any) -> bool:
    return isinstance(model, type) and (
        issubclass(model, BaseModel) or dataclasses.is_dataclass(model)
    )


def _fields(model: type) -> list[str]:
    if issubclass(model, BaseModel):
        return list(model.model_fields)
    return [f.name for f in dataclasses.fields(model)]  # type: ignore[arg-type]


def _field_type(model: type, name: str) -> Any:
    if issubclass(model, BaseModel):
        return model.model_fields[name].annotation
    return {f.name: f.type for f in dataclasses.fields(model)}[name]  # type: ignore[arg-type]


def _resolve(path: str) -> None:
    """Refuse a path that does not name one setting, saying what its level holds."""
    parts = path.split(".")
    if parts[0] not in SECTIONS:
        raise SettingError(f"unknown setting {path!r}: paths start with {', '.join(SECTIONS)}")
    if path in FIXED:
        raise SettingError(f"{path} cannot be swept: {FIXED[path]}")
    model: Any = SECTIONS[parts[0]]
    for i, name in enumerate(parts[1:], 1):
        where = ".".join(parts[:i])
        if not _is_group(model):
            raise SettingError(f"unknown setting {path!r}: {where} is a value, not a group")
        if name not in _fields(model):
            raise SettingError(f"unknown setting {path!r}: {where} has {', '.join(_fields(model))}")
        model = _field_type(model, name)
    if _is_group(model):
        raise SettingError(f"{path!r} is a group: name one of {', '.join(_fields(model))}")


def apply(changes: dict[str, Any]) -> tuple[RigSettings, EpisodeSettings, dict[str, Any]]:
    """The rig and episode settings with ``changes`` applied, validated by their models, and
    the learner's changes checked against ``LearnerConfig`` (its defaults depend on the
    episode and the seed: ``pilco_rig.default_learner_config``)."""
    docs: dict[str, dict[str, Any]] = {
        "sim": RigSettings().model_dump(mode="json"),
        "episode": EpisodeSettings().model_dump(mode="json"),
        "learner": {},
    }
    for path, value in changes.items():
        _resolve(path)
        section, *keys = path.split(".")
        node = docs[section]
        for k in keys[:-1]:
            node = node[k]
        node[keys[-1]] = value
    rig = _validated(changes, "sim", lambda: RigSettings.model_validate(docs["sim"]))
    episode = _validated(
        changes, "episode", lambda: EpisodeSettings.model_validate(docs["episode"])
    )
    learner = docs["learner"]
    if learner:
        base = dataclasses.asdict(default_learner_config(episode, 0))
        adapter = TypeAdapter(LearnerConfig)
        checked = _validated(
            changes, "learner", lambda: adapter.validate_python({**base, **learner})
        )
        learner = {k: getattr(checked, k) for k in learner}
    return rig, episode, learner


def _validated(changes: dict[str, Any], section: str, validate: Callable[[], T]) -> T:
    try:
        return validate()
    except ValidationError as e:
        wrong = "; ".join(
            f"{'.'.join([section, *map(str, err['loc'])])}: {err['msg']}" for err in e.errors()
        )
        raise SettingError(f"{_describe(changes)}: {wrong}") from None


def _describe(changes: dict[str, Any]) -> str:
    return ", ".join(f"{k}={json.dumps(v)}" for k, v in changes.items()) or "the defaults"


def parse_set(text: str) -> tuple[str, list[Any]]:
    """``"sim.servo.jerk=0,0.9,1.8"`` -> ``("sim.servo.jerk", [0, 0.9, 1.8])``, each value
    checked alone (with every other setting at its default) and given in the form the
    settings' model makes of it (``"0.9"`` -> 0.9)."""
    path, eq, rest = text.partition("=")
    path = path.strip()
    if not eq or not path or not rest.strip():
        raise SettingError(f"--set {text!r}: write PATH=VALUE[,VALUE...]")
    _resolve(path)
    values = []
    for raw in split_values(rest):
        if raw == "":
            raise SettingError(f"--set {text!r}: an empty value")
        value = _value(raw)
        rig, episode, learner = apply({path: value})
        values.append(_canonical(path, rig, episode, learner))
    if len({json.dumps(v) for v in values}) != len(values):
        raise SettingError(f"--set {text!r}: a value is given twice")
    return path, values


def _canonical(
    path: str, rig: RigSettings, episode: EpisodeSettings, learner: dict[str, Any]
) -> Any:
    section, *keys = path.split(".")
    if section == "learner":
        return learner[keys[0]]
    node: Any = (rig if section == "sim" else episode).model_dump(mode="json")
    for k in keys:
        node = node[k]
    return node


# -- the grid --------------------------------------------------------------------------------
@dataclass(frozen=True)
class RunSpec:
    block: int
    setup: int
    seed: int
    changes: tuple[tuple[str, Any], ...]  # (path, value) per swept setting, in --set order

    @property
    def setting(self) -> str:
        """The swept values as text (``"sim.servo.jerk=0.9 learner.restarts=2"``)."""
        return " ".join(f"{p}={json.dumps(v)}" for p, v in self.changes) or "defaults"

    @property
    def name(self) -> str:
        raw = f"B{self.block}-setup{self.setup}-seed{self.seed}" + "".join(
            f"-{p}={json.dumps(v, separators=(',', ':'))}" for p, v in self.changes
        )
        safe = re.sub(r"[^A-Za-z0-9._=+-]", "_", raw)
        if safe != raw:  # two values could map to the same safe name: keep them apart
            safe += "-" + hashlib.sha1(raw.encode()).hexdigest()[:8]
        return safe


@dataclass(frozen=True)
class SweepPlan:
    blocks: tuple[int, ...] = (2,)
    setups: tuple[int, ...] = (1,)
    seeds: tuple[int, ...] = (0, 1, 2, 3)
    iterations: int = 10  # learning iterations after the random trial
    test_runs: int = 5  # extra runs of the final policy
    grid: tuple[tuple[str, tuple[Any, ...]], ...] = ()  # (path, values) per --set

    def settings(self) -> list[tuple[tuple[str, Any], ...]]:
        """Every combination of the swept values, the first values first (the baseline)."""
        paths = [p for p, _ in self.grid]
        return [tuple(zip(paths, combo)) for combo in itertools.product(*(v for _, v in self.grid))]

    def runs(self) -> Iterator[RunSpec]:
        for changes in self.settings():
            for setup in self.setups:
                for block in self.blocks:
                    for seed in self.seeds:
                        yield RunSpec(block, setup, seed, changes)

    def to_json(self) -> dict[str, Any]:
        return {**dataclasses.asdict(self), "grid": [[p, list(v)] for p, v in self.grid]}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> SweepPlan:
        return cls(
            tuple(d["blocks"]),
            tuple(d["setups"]),
            tuple(d["seeds"]),
            int(d["iterations"]),
            int(d["test_runs"]),
            tuple((p, tuple(v)) for p, v in d["grid"]),
        )


def make_plan(
    blocks: Sequence[int],
    setups: Sequence[int],
    seeds: Sequence[int],
    iterations: int,
    test_runs: int,
    sets: Sequence[str],
) -> SweepPlan:
    """The plan of a ``pilco-lab sweep`` command line, checked whole before anything runs."""
    grid = [parse_set(s) for s in sets]
    paths = [p for p, _ in grid]
    if len(set(paths)) != len(paths):
        raise SettingError("a setting is swept twice: give all its values in one --set")
    if iterations < 1 or test_runs < 0:
        raise SettingError("--iterations must be >= 1 and --test-runs >= 0")
    plan = SweepPlan(
        tuple(blocks),
        tuple(setups),
        tuple(seeds),
        iterations,
        test_runs,
        tuple((p, tuple(v)) for p, v in grid),
    )
    for changes in plan.settings():  # combinations can be invalid where single values are not
        apply(dict(changes))
    return plan
