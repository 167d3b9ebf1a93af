"""The ``pilco-lab`` command line.

- ``pilco-lab serve [--host H] [--port P] [--db PATH] [--viser-port Q] [--driver lynx --serial
  /dev/ttyUSB0 --camera openni]``: the web service (uvicorn + FastAPI, server/api/app.py) with
  the simulated arm (or the real one) and SQLite under ``data/``; the settings come from
  ServiceSettings (``PILCO_*`` variables), the flags override them.
- ``pilco-lab demo``: PILCO on the toy arm (learner.toy): one random trial, then learning
  iterations, printing the distance to the target after each trial; the learner's whole state
  is saved to ``data/demo/learner.npz``.
- ``pilco-lab run --block B2 --setup 1 --iterations 10 --seed 0 [--json]``: the paper's
  Algorithm 1 on the MuJoCo simulation (server/headless.py): one line per trial (or one JSON
  object per trial with ``--json``), a progress bar on stderr; trials and the learner state go
  to ``data/runs/<block>-setup<k>-seed<s>-<time>/``.
- ``pilco-lab reproduce independent|sequential|collision|all|report [--ray [ADDRESS]]``: the
  paper's experiments on the simulation (server/reproduce/), report under
  ``data/reports/rss2011/``.
- ``pilco-lab sweep --blocks B2 --setups 1 --seeds 0-7 --set sim.servo.jerk=0,0.9,1.8 --out DIR
  [--ray [ADDRESS]]``: headless sessions over a grid of settings and seeds (server/sweep/).
- ``pilco-lab compare BASE OTHER... [--out FILE]``: sweeps run for run, paired by block, setup
  and seed, with bootstrap intervals against the first (server/sweep/compare.py).
- ``pilco-lab bench learner|robot|service|safety|sweep|view``: benchmark tables
  (``data/bench/<what>.json``).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import get_args

from server.robot.config import Baud, Driver  # pydantic only: the CLI's choices are the types'

DATA = Path(os.environ.get("PILCO_DATA", "data"))


def _setup_numerics() -> None:
    """One BLAS thread, and jax's compile cache: ``$PILCO_JAX_CACHE`` if set (as the service's
    worker and the experiments' jobs read it), else ``data/jax-cache``."""
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    from learner import enable_compilation_cache

    enable_compilation_cache(os.environ.get("PILCO_JAX_CACHE") or DATA / "jax-cache")


def demo(trials: int, seed: int) -> int:
    _setup_numerics()
    from learner.toy import learn_toy

    t0 = time.perf_counter()
    print(
        f"PILCO on the toy arm: 1 random trial + {trials - 1} learning iterations "
        f"(seed {seed}); distance of the block to the target at T:"
    )

    def report(i: int, d: float) -> None:
        kind = "random" if i == 0 else "policy"
        print(
            f"  trial {i:2d} ({kind}): {100 * d:6.2f} cm   [{time.perf_counter() - t0:5.1f} s]",
            flush=True,
        )

    session = learn_toy(trials, seed=seed, on_trial=report)
    model = session.learner.model
    print(
        f"GP noise std (cm): {[round(100 * float(v), 2) for v in model.noise_std]}, "
        f"signal-to-noise: {[round(float(v), 1) for v in model.snr]}"
    )
    out = DATA / "demo" / "learner.npz"
    out.parent.mkdir(parents=True, exist_ok=True)
    session.learner.save(out)
    print(f"learner saved to {out}")
    return 0


def serve(args) -> int:
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    os.environ.setdefault("MUJOCO_GL", "egl")
    import uvicorn

    from server.api.app import create_app
    from server.settings import ServiceSettings

    flags = {
        k: v
        for k, v in (
            ("host", args.host),
            ("port", args.port),
            ("db", args.db),
            ("viser_port", args.viser_port),
            ("token", args.token),
            ("driver", args.driver),
            ("serial", args.serial),
            ("baud", args.baud),
            ("camera", args.camera),
            ("calibration", args.calibration),
        )
        if v is not None
    }
    settings = ServiceSettings(**flags)
    if not args.no_warmup:  # compile the learner's functions ahead (server/warmup.py)
        from server.warmup import start_in_background

        cache = Path(os.environ.get("PILCO_JAX_CACHE") or settings.data / "jax-cache")
        cache.mkdir(parents=True, exist_ok=True)
        start_in_background(cache)
    print(
        f"pilco-lab: http://{settings.host}:{settings.port} (API docs at /docs), "
        f"database {settings.db_path}",
        flush=True,
    )
    # the graceful wait is short: open WebSockets and MJPEG streams never end by themselves,
    # and the workers hold the arm and commit their trials on their own (server/worker.py)
    uvicorn.run(
        create_app(settings),
        host=settings.host,
        port=settings.port,
        log_level="warning",
        timeout_graceful_shutdown=2,
    )
    return 0


def _block(text: str) -> int:
    k = int(text.upper().removeprefix("B"))
    if not 2 <= k <= 6:
        raise argparse.ArgumentTypeError(f"{text}: the blocks to learn are B2..B6")
    return k


def parse_seeds(texts: list[str]) -> list[int]:
    """``["0-3", "7"]`` -> ``[0, 1, 2, 3, 7]``."""
    seeds: list[int] = []
    for text in texts:
        first, dash, last = text.partition("-")
        lo, hi = int(first), int(last) if dash else int(first)
        if hi < lo:
            raise ValueError(f"seed range {text}: the end is before the start")
        seeds += [s for s in range(lo, hi + 1) if s not in seeds]
    return seeds


def _seeds(parser: argparse.ArgumentParser, texts: list[str]) -> list[int]:
    try:
        return parse_seeds(texts)
    except ValueError as e:
        parser.error(f"--seeds: {e}")


def _backend(args):
    from server.experiments.executor import Backend

    return Backend(processes=args.processes, ray=args.ray, retries=args.retries)


def _add_backend(p: argparse.ArgumentParser) -> None:
    p.add_argument("--processes", type=int, default=None, help="default: all cores")
    p.add_argument(
        "--ray",
        nargs="?",
        const="local",
        default=None,
        metavar="ADDRESS",
        help="run on Ray: 'local' (the default) starts a cluster here, 'auto' or an address "
        "joins one (pip install -e '.[ray]')",
    )
    p.add_argument(
        "--retries", type=int, default=2, help="re-runs of a run whose worker died (default 2)"
    )


def run(args, parser: argparse.ArgumentParser) -> int:
    _setup_numerics()
    os.environ.setdefault("MUJOCO_GL", "egl")
    import json

    from tqdm import tqdm

    from server.headless import next_trial, save_run, start_run
    from server.pilco_rig import default_learner_config
    from server.robot.tasks import Task
    from server.sweep import SettingError
    from server.sweep.grid import apply

    task = Task(args.block, args.setup)
    try:
        rig, episode, learner = apply(dict(_one_protocol(parser, args.set, "run")))
    except SettingError as e:
        parser.error(str(e))
    settings = rig.model_copy(update={"realtime": args.realtime or rig.realtime})
    config = default_learner_config(episode, args.seed, **learner)
    started = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
    out = DATA / "runs" / f"B{task.block}-setup{task.setup}-seed{args.seed}-{started}"
    if not args.json:
        print(
            f"PILCO on the simulated arm: {task.name}, {args.iterations} trials "
            f"(1 random + {args.iterations - 1} learning iterations), seed {args.seed}"
        )
    session = start_run(task, args.seed, settings, config, episode, obstacles=args.obstacles)
    for _ in tqdm(range(args.iterations), desc="run", unit="trial", file=sys.stderr):
        report = next_trial(session)
        tqdm.write(json.dumps(vars(report)) if args.json else report.line(), file=sys.stdout)
    save_run(session, out)
    session.robot.__exit__(None, None, None)
    if not args.json:
        model = session.learner.model  # None after the random trial alone (--iterations 1)
        if model is not None:
            print(
                f"GP noise std (cm): {[round(100 * float(v), 2) for v in model.noise_std]}, "
                f"signal-to-noise: {[round(float(v), 1) for v in model.snr]}"
            )
        print(f"trials and learner saved to {out}")
    return 0


def _one_protocol(parser: argparse.ArgumentParser, texts: list[str], what: str) -> tuple:
    """``--set PATH=VALUE`` options as ``((path, value), ...)``: one value each, once each."""
    from server.sweep import SettingError
    from server.sweep.grid import parse_set

    try:
        parsed = [parse_set(text) for text in texts]
    except SettingError as e:
        parser.error(str(e))
    if any(len(values) != 1 for _, values in parsed):
        parser.error(f"{what} runs one protocol: give each --set one value")
    if len({path for path, _ in parsed}) != len(parsed):
        parser.error("a setting is given twice")
    return tuple((path, values[0]) for path, values in parsed)


def reproduce(args, parser: argparse.ArgumentParser) -> int:
    from server.reproduce import Plan
    from server.reproduce import main as run_reproduction

    changes = _one_protocol(parser, args.set, "reproduce")
    plan = Plan(
        blocks=tuple(args.blocks),
        seeds=tuple(_seeds(parser, args.seeds)),
        iterations=args.iterations,
        test_runs=args.test_runs,
        collision_trials=args.collision_trials,
        changes=changes,
        transfer_rescue=args.transfer_rescue,
        transfer_policy=args.transfer_policy,
    )
    out = args.out or DATA / "reports" / "rss2011"
    try:
        report, outcome = run_reproduction(args.what, out, plan, _backend(args))
    except ValueError as e:  # runs stored under other settings
        parser.error(str(e))
    print(f"report: {report} (raw results: {out / 'results.json'})")
    return _failed(outcome)


def _failed(outcome) -> int:
    if outcome.failed:
        print(f"{len(outcome.failed)} runs failed: {', '.join(outcome.failed)}", file=sys.stderr)
        return 1
    return 0


def sweep(args, parser: argparse.ArgumentParser) -> int:
    from server.sweep import SettingError, make_plan
    from server.sweep import main as run_sweep

    try:
        plan = make_plan(
            args.blocks,
            args.setups,
            _seeds(parser, args.seeds),
            args.iterations,
            args.test_runs,
            args.set,
        )
        summary, outcome = run_sweep(plan, args.out, _backend(args))
    except SettingError as e:  # a bad --set, or a folder whose runs were made otherwise
        parser.error(str(e))
    print(f"summary: {summary} (every run: {args.out / 'results.json'})")
    return _failed(outcome)


def compare(args, parser: argparse.ArgumentParser) -> int:
    from server.sweep.compare import main as run_compare

    try:
        print(run_compare(args.folders, args.out), end="")
    except ValueError as e:
        parser.error(str(e))
    if args.out is not None:
        print(f"written to {args.out}")
    return 0


def calibrate(args, parser: argparse.ArgumentParser) -> int:
    from server.calibrate import main as run_calibrate
    from server.sweep import SettingError

    _setup_numerics()
    os.environ.setdefault("MUJOCO_GL", "egl")
    try:
        table = run_calibrate(
            args.out,
            args.set,
            _seeds(parser, args.seeds),
            args.iterations,
            args.test_runs,
            _backend(args),
        )
    except (SettingError, ValueError) as e:
        parser.error(str(e))
    print(table.read_text())
    print(f"written to {table}")
    return 0


def bench(what: str, cpu: int | None, tries: int = 5) -> int:
    _setup_numerics()
    if what == "safety":
        from server.bench.safety import run as run_safety

        run_safety(DATA / "bench", tries)
        return 0
    if what == "service":
        from server.bench.service import run as run_service

        run_service(DATA / "bench")
        return 0
    if what == "view":
        from server.bench.view import run as run_view

        run_view(DATA / "bench")
        return 0
    if what == "sweep":
        from server.bench.sweep import run as run_sweep_bench

        run_sweep_bench(DATA / "bench")
        return 0
    if what == "robot":
        os.environ.setdefault("MUJOCO_GL", "egl")
        from server.bench.robot import run as run_robot

        run_robot(DATA / "bench", cpu=cpu)
        return 0
    from server.bench.learner import run as run_learner

    run_learner(DATA / "bench", cpu=cpu)
    return 0


def _serve_args(s: argparse.ArgumentParser) -> None:
    s.add_argument("--host", help="bind address (default 127.0.0.1)")
    s.add_argument("--port", type=int, help="API and dashboard port (default 8000)")
    s.add_argument("--db", type=Path, help="SQLite file (default data/pilco.db)")
    s.add_argument("--viser-port", type=int, help="3-D view port (default 8080)")
    s.add_argument("--token", help="bearer token (required off loopback; generated if absent)")
    s.add_argument(
        "--driver",
        choices=get_args(Driver),
        help="default driver of new sessions: sim (MuJoCo, the default) or lynx (the real arm)",
    )
    s.add_argument("--serial", help="the SSC-32's serial port (default /dev/ttyUSB0)")
    s.add_argument(
        "--baud", type=int, choices=get_args(Baud), help="the SSC-32's baud rate (default 9600)"
    )
    s.add_argument(
        "--camera",
        help="the real arm's camera: openni[:uri or file.oni] (default),"
        " realsense[:serial] or replay:<frames.npz>",
    )
    s.add_argument(
        "--calibration",
        type=Path,
        help="the arm's calibration JSON (default data/calibration/lynx.json)",
    )
    s.add_argument(
        "--no-warmup",
        action="store_true",
        help="do not compile the learner ahead in the background (server/warmup.py)",
    )


def _warmup_args(w: argparse.ArgumentParser) -> None:
    w.add_argument(
        "--cache",
        type=Path,
        default=Path(os.environ.get("PILCO_JAX_CACHE") or DATA / "jax-cache"),
        help="jax's compilation cache (default $PILCO_JAX_CACHE or data/jax-cache)",
    )


def warmup(args) -> int:
    from server.warmup import main as compile_ahead

    done = compile_ahead(args.cache)
    print(f"compiled ahead into {args.cache}" if done else "another warm-up holds the cache")
    return 0


def _run_args(r: argparse.ArgumentParser) -> None:
    r.add_argument("--block", type=_block, default=2, help="B2..B6 (default B2)")
    r.add_argument(
        "--setup",
        type=int,
        choices=[1, 2],
        default=1,
        help="1: start above the tower's top; 2: below it",
    )
    r.add_argument(
        "--iterations",
        type=int,
        default=10,
        help="trials in all, the random one included (default 10)",
    )
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--json", action="store_true", help="one JSON object per trial")
    r.add_argument(
        "--obstacles",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="plan with the tower as Gaussian obstacles (default: setup 2 only)",
    )
    r.add_argument("--realtime", action="store_true", help="pace the simulation to real time")
    r.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="PATH=VALUE",
        help="a setting changed from the defaults, as sweep's --set names it, e.g. "
        "learner.policy_maxiter=20 (repeat for more)",
    )


def _reproduce_args(rp: argparse.ArgumentParser) -> None:
    rp.add_argument("what", choices=["independent", "sequential", "collision", "all", "report"])
    rp.add_argument(
        "--out", type=Path, default=None, help="report folder (default data/reports/rss2011)"
    )
    rp.add_argument("--blocks", type=_block, nargs="+", default=[2, 3, 4, 5, 6])
    rp.add_argument("--seeds", nargs="+", default=["0-3"], help="seeds or ranges (0-3)")
    rp.add_argument("--iterations", type=int, default=9)
    rp.add_argument("--test-runs", type=int, default=10)
    rp.add_argument("--collision-trials", type=int, default=10)
    rp.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="PATH=VALUE",
        help="a setting changed in every run, as sweep's --set names it, e.g. "
        "episode.aim_scale=0 (repeat for more; the report says which)",
    )
    rp.add_argument(
        "--transfer-rescue",
        choices=["holding", "previous"],  # reproduce.plan.TRANSFER_RESCUES (a light import)
        default="holding",
        help="sequential: where a transferred block's stalled searches start again, the new "
        "block's holding policy (as a transferred session) or the previous block's policy",
    )
    rp.add_argument(
        "--transfer-policy",
        choices=["previous", "holding"],  # reproduce.plan.TRANSFER_POLICIES
        default="previous",
        help="sequential: the policy a transferred block's first search starts from, the "
        "previous block's (the paper's transfer) or the new block's holding policy (the data "
        "and the model transferred only, the paper's ablation)",
    )
    _add_backend(rp)


def _sweep_args(sw: argparse.ArgumentParser) -> None:
    sw.add_argument("--blocks", type=_block, nargs="+", default=[2], help="default B2")
    sw.add_argument("--setups", type=int, nargs="+", choices=[1, 2], default=[1])
    sw.add_argument("--seeds", nargs="+", default=["0-3"], help="seeds or ranges (0-7)")
    sw.add_argument("--iterations", type=int, default=10, help="after the random trial")
    sw.add_argument("--test-runs", type=int, default=5, help="runs of the final policy")
    sw.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="PATH=V1,V2",
        help="sweep a setting: a dotted path into sim (the rig), episode or learner, and its "
        "values, e.g. sim.servo.jerk=0,0.9,1.8 (repeat for a grid)",
    )
    sw.add_argument("--out", type=Path, required=True, help="the sweep's folder (resumable)")
    _add_backend(sw)


def _compare_args(c: argparse.ArgumentParser) -> None:
    c.add_argument(
        "folders",
        type=Path,
        nargs="+",
        help="sweep folders; the first's first setting is the baseline",
    )
    c.add_argument("--out", type=Path, default=None, help="also write the tables here (markdown)")


def _calibrate_args(c: argparse.ArgumentParser) -> None:
    c.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="PATH=VALUE",
        help="a simulator (or episode, learner) setting to measure, e.g. "
        "sim.servo.jerk=0.6 (repeat for more)",
    )
    c.add_argument("--seeds", nargs="+", default=["0-3"], help="learning runs' seeds")
    c.add_argument("--iterations", type=int, default=10, help="after the random trial")
    c.add_argument("--test-runs", type=int, default=5, help="runs of the final policy")
    c.add_argument("--out", type=Path, default=DATA / "reports" / "calibration")
    _add_backend(c)


def _demo_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--trials", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)


def _bench_args(b: argparse.ArgumentParser) -> None:
    b.add_argument("what", choices=["learner", "robot", "service", "safety", "sweep", "view"])
    b.add_argument("--cpu", type=int, default=None, help="pin to this CPU")
    b.add_argument("--tries", type=int, default=5, help="safety: e-stops per state")


#: command: (help, its arguments, what runs it with the parsed arguments and its parser)
COMMANDS = {
    "serve": (
        "the web service (API, dashboard) on the simulated or the real arm",
        _serve_args,
        lambda a, p: serve(a),
    ),
    "demo": (
        "the headless learner demo on the toy arm",
        _demo_args,
        lambda a, p: demo(a.trials, a.seed),
    ),
    "warmup": (
        "compile the learner's functions ahead into jax's cache",
        _warmup_args,
        lambda a, p: warmup(a),
    ),
    "run": ("a headless PILCO session on the simulated arm", _run_args, run),
    "reproduce": (
        "the paper's experiments in simulation (Tables I-III)",
        _reproduce_args,
        reproduce,
    ),
    "sweep": ("headless sessions over a grid of settings and seeds", _sweep_args, sweep),
    "compare": ("sweeps side by side, paired by seed", _compare_args, compare),
    "calibrate": (
        "the simulated arm's noise against the paper's figures",
        _calibrate_args,
        calibrate,
    ),
    "bench": (
        "benchmarks: learner, robot, service, safety, sweep, view",
        _bench_args,
        lambda a, p: bench(a.what, a.cpu, a.tries),
    ),
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="pilco-lab", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    parsers = {}
    for name, (text, add_args, _) in COMMANDS.items():
        parsers[name] = sub.add_parser(name, help=text)
        add_args(parsers[name])
    args = parser.parse_args(argv)
    return COMMANDS[args.command][2](args, parsers[args.command])


if __name__ == "__main__":
    sys.exit(main())
