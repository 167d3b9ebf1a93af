"""The ``pilco-lab`` command line.

- ``pilco-lab serve``: until the web service exists (issue 4) this runs the headless learner
  demo below, so the README's first command already shows the learner at work.
- ``pilco-lab demo``: PILCO on the toy arm (learner.toy): one random trial, then learning
  iterations, printing the distance to the target after each trial; the learner's whole state
  is saved to ``data/demo/learner.npz``.
- ``pilco-lab bench learner``: the learner benchmark table (``data/bench/learner.json``).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

DATA = Path(os.environ.get("PILCO_DATA", "data"))


def _setup_numerics() -> None:
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    from learner import enable_compilation_cache

    enable_compilation_cache(DATA / "jax-cache")


def demo(trials: int, seed: int) -> int:
    _setup_numerics()
    from learner.toy import learn_toy

    t0 = time.perf_counter()
    print(f"PILCO on the toy arm: 1 random trial + {trials - 1} learning iterations "
          f"(seed {seed}); distance of the block to the target at T:")

    def report(i: int, d: float) -> None:
        kind = "random" if i == 0 else "policy"
        print(f"  trial {i:2d} ({kind}): {100 * d:6.2f} cm   [{time.perf_counter() - t0:5.1f} s]",
              flush=True)

    session = learn_toy(trials, seed=seed, on_trial=report)
    model = session.learner.model
    print(f"GP noise std (cm): {[round(100 * float(v), 2) for v in model.noise_std]}, "
          f"signal-to-noise: {[round(float(v), 1) for v in model.snr]}")
    out = DATA / "demo" / "learner.npz"
    out.parent.mkdir(parents=True, exist_ok=True)
    session.learner.save(out)
    print(f"learner saved to {out}")
    return 0


def bench(what: str, cpu: int | None) -> int:
    _setup_numerics()
    if what != "learner":
        print(f"unknown benchmark {what!r}", file=sys.stderr)
        return 2
    from server.bench import run

    run(DATA / "bench", cpu=cpu)
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="pilco-lab", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for name, help_ in (("serve", "run pilco-lab (for now: the headless learner demo)"),
                        ("demo", "the headless learner demo on the toy arm")):
        p = sub.add_parser(name, help=help_)
        p.add_argument("--trials", type=int, default=10)
        p.add_argument("--seed", type=int, default=0)
    b = sub.add_parser("bench", help="benchmarks: learner")
    b.add_argument("what", choices=["learner"])
    b.add_argument("--cpu", type=int, default=None, help="pin to this CPU")
    args = parser.parse_args(argv)
    if args.command in ("serve", "demo"):
        return demo(args.trials, args.seed)
    return bench(args.what, args.cpu)


if __name__ == "__main__":
    sys.exit(main())
