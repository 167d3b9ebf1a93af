"""What a reproduction runs: the experiments, their settings (``Plan``) and one name per run."""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

EXPERIMENTS = ("independent", "sequential", "collision")
TRANSFER_RESCUES = ("holding", "previous")
TRANSFER_POLICIES = ("previous", "holding")


@dataclass(frozen=True)
class Plan:
    """``iterations``: learning iterations of an independent controller, and the most a block
    gets in the sequential experiment, which moves on to the next block as soon as the tests
    after an iteration meet the criterion (Table I): the median distance at T of the
    ``test_runs`` at most ``criterion_cm`` and at least ``criterion_deposit`` deposited.
    ``transfer_rescue``: where a transferred block's stalled searches start again (the
    sequential experiment): ``holding``, the new block's holding policy, as a transferred
    session's worker does; ``previous``, the previous block's final policy.
    ``transfer_policy``: the policy a transferred block's first search starts from: ``previous``,
    the previous block's final policy (RSS 2011 Sec. V-B reuses "both the dynamics model and the
    controller parameters"), or ``holding``, the new block's holding policy, so that only the
    data and the model are transferred (the paper's ablation: "resetting the controller
    parameters to zero and retraining leads to very similar results")."""

    blocks: tuple[int, ...] = (2, 3, 4, 5, 6)
    seeds: tuple[int, ...] = (0, 1, 2, 3)
    iterations: int = 9
    test_runs: int = 10
    collision_trials: int = 10
    experiments: tuple[str, ...] = EXPERIMENTS
    criterion_cm: float = 1.5
    criterion_deposit: float = 0.8
    #: settings changed from their defaults in every run, as ``pilco-lab sweep --set`` names
    #: them (``(("episode.aim_scale", 0.0), ...)``): the protocol the report is about
    changes: tuple[tuple[str, Any], ...] = ()
    transfer_rescue: str = "holding"
    transfer_policy: str = "previous"

    def __post_init__(self) -> None:
        if self.transfer_rescue not in TRANSFER_RESCUES:
            raise ValueError(f"transfer_rescue: one of {TRANSFER_RESCUES}")
        if self.transfer_policy not in TRANSFER_POLICIES:
            raise ValueError(f"transfer_policy: one of {TRANSFER_POLICIES}")

    def protocol(self) -> dict[str, Any]:
        """What must agree between a folder's stored runs and more runs made into it: what
        shapes a run and what scores it (the cap and the criterion are Table I's)."""
        return {
            "changes": list(self.changes),
            "transfer_rescue": self.transfer_rescue,
            "transfer_policy": self.transfer_policy,
            "iterations": self.iterations,
            "test_runs": self.test_runs,
            "collision_trials": self.collision_trials,
            "criterion_cm": self.criterion_cm,
            "criterion_deposit": self.criterion_deposit,
        }

    def joined(self, other: Plan) -> Plan:
        """This plan with ``other``'s blocks, seeds and experiments added: what a folder was
        asked for over two commands of one protocol (its plan.json)."""
        return replace(
            self,
            blocks=tuple(sorted({*self.blocks, *other.blocks})),
            seeds=tuple(sorted({*self.seeds, *other.seeds})),
            experiments=tuple(
                e for e in EXPERIMENTS if e in self.experiments or e in other.experiments
            ),
        )

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Plan:
        """From a stored plan.json (keys of older plans that are gone are ignored)."""
        names = {f.name for f in fields(cls)}
        kw = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items() if k in names}
        kw["changes"] = tuple((p, v) for p, v in kw.get("changes", ()))
        return cls(**kw)

    def meets(self, tests: list[dict[str, Any]]) -> bool:
        """Whether test runs meet the criterion (Table I)."""
        if not tests:
            return False
        distance = np.median([t["distance_cm"] for t in tests])
        return bool(
            distance <= self.criterion_cm
            and np.mean([t["deposit"] for t in tests]) >= self.criterion_deposit
        )

    def runs(self) -> list[tuple]:
        out = []
        if "independent" in self.experiments:
            out += [("independent", b, s) for s in self.seeds for b in self.blocks]
        if "sequential" in self.experiments:
            out += [("sequential", s) for s in self.seeds]
        if "collision" in self.experiments:
            out += [
                ("collision", b, s, w)
                for s in self.seeds
                for b in self.blocks
                for w in (True, False)
            ]
        return out


def run_name(spec: tuple) -> str:
    if spec[0] == "collision":
        return f"collision-B{spec[1]}-seed{spec[2]}-{'with' if spec[3] else 'without'}"
    if spec[0] == "sequential":
        return f"sequential-seed{spec[1]}"
    return f"independent-B{spec[1]}-seed{spec[2]}"


# -- one run ---------------------------------------------------------------------------------
