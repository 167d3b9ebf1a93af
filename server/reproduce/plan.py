"""What a reproduction runs: the experiments, their settings (``Plan``) and one name per run."""

from __future__ import annotations

from dataclasses import dataclass

EXPERIMENTS = ("independent", "sequential", "collision")


@dataclass(frozen=True)
class Plan:
    blocks: tuple[int, ...] = (2, 3, 4, 5, 6)
    seeds: tuple[int, ...] = (0, 1, 2, 3)
    iterations: int = 9
    test_runs: int = 10
    sequential_trials: int = 2
    collision_trials: int = 10
    experiments: tuple[str, ...] = EXPERIMENTS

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
