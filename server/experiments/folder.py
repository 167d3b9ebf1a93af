"""A results folder's settings: every setting its runs used, stored in its ``plan.json``, and
what differs from now, so that a default changed since cannot mix two protocols in one folder
(``pilco-lab reproduce`` and ``pilco-lab sweep``)."""

from __future__ import annotations

import dataclasses
import json
from typing import Any


def resolved_settings(changes: tuple[tuple[str, Any], ...] = ()) -> dict:
    """Every setting a run uses: the defaults with ``changes`` (``--set`` paths), the
    learner's but the seed, as JSON stores them (lists, not tuples)."""
    from ..pilco_rig import default_learner_config
    from ..sweep.grid import apply

    rig, episode, learner = apply(dict(changes))
    config = dataclasses.asdict(default_learner_config(episode, 0, **learner))
    config.pop("seed")
    return json.loads(
        json.dumps(
            {
                "sim": rig.model_dump(mode="json"),
                "episode": episode.model_dump(mode="json"),
                "learner": config,
            }
        )
    )


def as_stored(stored: dict, now: dict) -> dict:
    """A folder's stored settings read as a stored session's are: a setting added since takes
    the value such runs ran with (the models' ``ADDED_LATER``) or, where a new setting left
    the old behaviour as its default, that default; a removed one reads as today's where
    today's code runs its value (``REMOVED``, else ``RemovedSetting``); the learner's missing
    fields, today's."""
    from ..robot.config import EpisodeSettings, RigSettings

    return {
        "sim": RigSettings.from_snapshot(stored.get("sim", {})).model_dump(mode="json"),
        "episode": EpisodeSettings.from_snapshot(stored.get("episode", {})).model_dump(mode="json"),
        "learner": {**now["learner"], **stored.get("learner", {})},
    }


def differences(a: dict, b: dict, prefix: str = "") -> list[str]:
    """``path: value there, value now`` for every leaf where ``a`` and ``b`` differ."""
    out = []
    for k in sorted(set(a) | set(b)):
        x, y = a.get(k), b.get(k)
        if isinstance(x, dict) and isinstance(y, dict):
            out += differences(x, y, f"{prefix}{k}.")
        elif x != y:
            out.append(f"{prefix}{k}: {x!r} there, {y!r} now")
    return out


def changed_since(stored_plan: dict, now: dict) -> list[str]:
    """The settings in which a folder's runs (its stored ``plan.json``) differ from ``now``;
    none for folders made before plans stored their settings."""
    if "settings" not in stored_plan:
        return []
    return differences(as_stored(stored_plan["settings"], now), now)
