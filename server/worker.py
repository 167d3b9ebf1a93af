"""The session worker: one OS process per active session that owns the robot driver, the
tracker and the learner, and runs the session's jobs one at a time.

The web process talks to it in two ways. Jobs are rows in the database: the worker claims the
oldest queued job of its session, runs it, and commits every finished trial (with its
prediction and the model and policy snapshots it was run with) in one transaction. Quick
requests (tracker seeding, the block's pixel, capture of start and target, a camera frame) go
over a pipe and are answered at once when idle and between control steps or L-BFGS iterations
when a job runs. ``stop`` (a process-shared flag) ends the current trial within one control
period; cancel is a flag in the database that the worker checks at the same points. E-stop
does not wait for those points: the watchdog thread (``server/safety.py``) holds the arm within
10 ms of the web process setting the session's e-stop flag, and the main thread then finds
every command refused. When the web process goes away (or says quit), the running trial ends
within a control period and is committed as incomplete, the job is marked ``interrupted`` (so
``resume`` continues it after a restart) and the worker exits.
The latest camera frame is written as JPEG to ``<data>/sessions/<id>/latest.jpg`` (replaced
atomically), so slow viewers never hold anything up.
"""

from __future__ import annotations

import os
import threading
import time
import traceback
from contextlib import suppress
from pathlib import Path

import numpy as np

from . import pilco_rig
from .robot.base import EStopped
from .rules import Action, Facts, blocked
from .safety import SafetyLine, Watchdog
from .session_camera import camera_of, needs_survey
from .transport import Reply
from .transport import error as _error

#: Seconds between an idle worker's looks for queued jobs the service did not wake it for.
CLAIM_EVERY = 1.0
MOVES = {
    "move": Action.move,
    "approach": Action.confirm_limits,
    "capture": Action.capture,
    "survey": Action.survey,
}


class JobCancelled(Exception):
    pass


class RiskRefused(Exception):
    """The forecast says the policy trial would likely enter the tower (real arm)."""


class ServiceGone(Exception):
    """The web process went away or said quit: end the job as interrupted and exit."""


class Worker:
    def __init__(self, session_id: int, db_path: str, data_dir: str, conn, line: SafetyLine):
        os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
        os.environ.setdefault("MUJOCO_GL", "egl")
        from learner import enable_compilation_cache

        from .db import make_engine
        from .store import SessionStore

        enable_compilation_cache(os.environ.get("PILCO_JAX_CACHE") or Path(data_dir) / "jax-cache")
        self.session_id, self.conn, self.line, self.stop = session_id, conn, line, line.stop
        self.leaving: str | None = None
        self.robot = None
        self.store = SessionStore(make_engine(Path(db_path)), session_id)
        self.dir = Path(data_dir) / "sessions" / str(session_id)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.job_id: int | None = None
        self.watchdog = Watchdog(
            line, lambda: self.robot.arm if self.robot else None, self._leave, self._give_up
        )
        self.watchdog.start()
        self._warming: threading.Thread | None = None
        self._woken = True  # look for queued jobs at once (a resumed or restarted worker)
        self._open(self.store.session())

    # -- set-up ------------------------------------------------------------------------------
    def _open(self, row) -> None:
        from .robot.config import EpisodeSettings, RigSettings, TrackerSettings
        from .robot.hardware import HardwareSettings, open_robot
        from .robot.tasks import Task
        from .robot.tracker import Tracker

        self.task = Task(row.block, row.setup)
        cfg = row.config
        self.settings = RigSettings.from_snapshot(cfg.get("sim", {}))
        self.episode = EpisodeSettings.from_snapshot(cfg.get("episode", {}))
        hardware = HardwareSettings.model_validate(cfg["hardware"]) if "hardware" in cfg else None
        if not row.hardware_confirmed:
            raise RuntimeError("the session's serial port and camera are not confirmed")
        robot = open_robot(
            row.driver, self.settings, hardware, self.task.n_tower, row.seed
        ).__enter__()
        if self.line.estop.is_set() or row.estop:  # before the first move, not a poll later
            robot.arm.estop()
            self.line.held.set()
        self.robot = robot
        self.tracker = Tracker(
            self.settings.block.edge, TrackerSettings.model_validate(cfg.get("tracker", {}))
        )
        self.rng = np.random.default_rng(row.seed + 1000 * self.store.trial_count())
        if row.limits_confirmed and not robot.arm.estopped:  # a real arm stays parked until
            with suppress(EStopped):  # the operator confirmed
                self._approach()
        self.learner = None
        self._pending = None  # the prediction of a policy whose trial the forecast refused
        self._told: dict | None = None  # the forecast of the trial about to run
        self._up = None  # the table's normal, fitted once per capture (pilco_rig.table_up)
        if row.seed_pixel is not None:  # a restarted worker: seed again where it was clicked
            pixel = self.robot.block_pixel() if self.robot.ground_truth else row.seed_pixel
            with suppress(ValueError):
                self.tracker.seed(self.robot.camera.latest(), *pixel)
        if row.start_state is not None and row.target is not None:
            self.learner = self._rebuild_learner(row)
            self._warm()
        self._write_jpeg(self.robot.camera.latest())

    def _approach(self) -> list[float]:
        """Close the gripper and ramp slowly to the task's start pose."""
        self.robot.arm.close_gripper()
        return self.robot.arm.move_to(
            self.task.start_pulses(self.settings), self.episode.ramp
        ).tolist()

    def _rebuild_learner(self, row):
        """The learner from the database: the committed trials of this session's ancestors
        (transfer) and its own, and the latest policy snapshot of the lineage."""
        from learner.policies import policy_from_dict

        config = pilco_rig.default_learner_config(
            self.episode, row.seed, **row.config.get("learner", {})
        )
        learner = self._fresh_learner(row, config)
        self._pending = None  # a refused policy is for the data it was searched on
        trials, policy = self.store.lineage_data(row, self.episode.model_controls)
        for states, controls, excluded in trials:
            learner.add_trial(states, controls, excluded)
        if policy is not None:
            learner.policy = policy_from_dict(
                {k: (np.asarray(v) if isinstance(v, list) else v) for k, v in policy.items()}
            )
        return learner

    def _fresh_learner(self, row, config):
        """A learner of the captured session ``row``, with no data."""
        return pilco_rig.make_learner(
            self.task,
            self.settings,
            row.start_state,
            row.target,
            row.obstacles or [],
            row.seed,
            self.episode,
            config,
            camera_of(row.config),
        )

    def _warm(self) -> None:
        """Trace the learner's functions for this session's shapes in a background thread,
        while the operator runs the random trial, so that a learn job starts its search at
        once: a throwaway learner of the same structure rehearses one learning iteration on
        synthetic data (``warmup.rehearse``; the service's warm-up only fills jax's cache,
        and every process traces again). Jobs and forecasts wait for it (``_warmed``)."""
        from . import warmup

        if self._warming is not None and self._warming.is_alive():
            return
        row, config = self.store.session(), self.learner.config
        points = max(len(self.learner.training_data()[0]), self.episode.horizon)
        if points >= config.sparse_threshold:  # FITC's functions: not rehearsed
            return
        spare = self._fresh_learner(row, warmup.quick(config))

        def rehearse() -> None:
            try:
                warmup.rehearse(spare, self.task, self.settings, points)
            except Exception:  # the job then compiles what it needs itself
                traceback.print_exc()

        self._warming = threading.Thread(target=rehearse, name="warm-up", daemon=True)
        self._warming.start()

    def _warmed(self, job=None) -> None:
        """Wait for the background warm-up (``_warm``), answering requests, e-stop and cancel
        while a ``job`` waits."""
        while self._warming is not None and self._warming.is_alive():
            self._warming.join(0.05)
            if job is not None:
                self._check(job)
        self._warming = None

    # -- the loop ----------------------------------------------------------------------------
    def run(self) -> None:
        """Answer requests; claim a queued job when the service says one is queued (``wake``),
        after a job, and otherwise every ``CLAIM_EVERY`` s; in between it waits on the pipe (an
        idle worker's SQLite query at every 50 ms poll cost a tenth of a core). The watchdog's
        ``_leave`` is seen at the next wake-up: an idle worker has no trial at stake."""
        next_claim = 0.0
        while self.leaving is None:
            if self.conn.poll(0.0 if self._woken else max(0.0, next_claim - time.monotonic())):
                self.service()
            if self.leaving is not None or (not self._woken and time.monotonic() < next_claim):
                continue
            self._woken, next_claim = False, time.monotonic() + CLAIM_EVERY
            job = self.store.claim()
            if job is not None:
                self._run_job(job)
                self._woken = True  # another may be queued behind it
        self.robot.__exit__(None, None, None)

    def service(self) -> None:
        """Answer pending quick requests (when idle, and while a job runs between steps). A
        quit, or a pipe whose other end is gone, only marks the worker as leaving: the running
        trial then ends at its next control step and is committed before the job ends."""
        while self.leaving is None and self.conn.poll():
            try:
                rid, kind, args = self.conn.recv()
            except (EOFError, OSError):
                self._leave("the service went away while the job ran")
                return
            if kind == "quit":
                self._leave("the service stopped while it ran")
                return
            if kind == "wake":  # a job is queued: claimed when the loop is free (no answer)
                self._woken = True
                continue
            with suppress(BrokenPipeError, OSError):
                self.conn.send((rid, self.handle(kind, args)))

    def _leave(self, reason: str) -> None:
        if self.leaving is None:
            self.leaving = reason
        self.stop.set()

    def _give_up(self) -> None:
        """The watchdog's last resort for an orphan whose main thread is stuck in a long
        computation (no trial is at stake there): mark the job and end the process."""
        if self.job_id is not None:
            self.store.finish(self.job_id, "interrupted", self.leaving)
        os._exit(3)

    # -- quick requests ----------------------------------------------------------------------
    def handle(self, kind: str, args: dict) -> Reply:
        try:
            if kind == "frame":
                self._write_jpeg(self.robot.camera.latest())
                return Reply(True, {})
            if kind == "suggest":
                u, v = self.robot.block_pixel()
                return Reply(True, {"u": u, "v": v})
            if self.job_id is not None:
                return _error(409, f"job {self.job_id} is running; wait for it or cancel it")
            if kind == "forecast":
                return self._forecast_reply()
            if kind == "detect":
                return self._detect()
            if kind in MOVES:  # the session's rules again, on the worker's own state
                reason = blocked(MOVES[kind], self._facts(args))
                if reason is not None:
                    return _error(409, reason)
            if kind == "seed":
                return self._seed(int(args["u"]), int(args["v"]))
            if kind == "capture":
                return self._capture(args)
            if kind == "survey":
                return self._survey()
            if kind == "approach":  # the web process stores the confirmation after this
                return Reply(True, {"sent": self._approach()})
            if kind == "move":
                sent = self.robot.arm.move_to(args["pulses"], float(args["duration"]))
                return Reply(True, {"sent": sent.tolist()})
            if kind == "target":
                return self._measure_target(int(args["u"]), int(args["v"]))
            if kind == "clear":
                self.robot.arm.reset_estop()
                self.line.held.clear()
                return Reply(True, {})
            return _error(400, f"unknown request {kind!r}")
        except EStopped:
            return self._cut()
        except Exception as e:  # a reply, never a dead worker
            return _error(500, f"{type(e).__name__}: {e}")

    def _facts(self, args: dict) -> Facts:
        row = self.store.session()
        return Facts(
            estop=self.robot.arm.estopped or self.line.estop.is_set(),
            job=None if self.job_id is None else f"job {self.job_id} is running",
            real=not self.robot.ground_truth,
            limits_confirmed=row.limits_confirmed,
            seeded=self.tracker.seeded,
            target=row.target is not None or args.get("target") is not None,
            captured=True,
            has_data=True,
            needs_survey=needs_survey(row.config, not self.robot.ground_truth),
        )

    def _cut(self) -> Reply:
        """409 for a move or capture that e-stop cut: where the arm holds now."""
        held = self.robot.arm.last_command
        return Reply(
            False,
            {
                "detail": "e-stop: the arm holds where it was when it came",
                "held": None if held is None else [float(u) for u in held],
            },
            409,
        )

    def _seed(self, u: int, v: int) -> Reply:
        import cv2

        from .robot.tracker import TrackerError

        frame = self.robot.camera.latest()
        try:
            obs = self.tracker.seed(frame, u, v)
        except TrackerError as e:  # a fact of the frame, not of the request's form
            return _error(409, str(e))
        mask = np.zeros(frame.depth.shape, np.uint8)
        xs, ys = self.tracker.last_region
        mask[ys, xs] = 1
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        outline = max(contours, key=len).reshape(-1, 2).tolist() if contours else []
        self.store.update(seed_pixel=[u, v])
        self.store.event("tracker", seeded=True, position=obs.position.tolist(), pixels=obs.pixels)
        return Reply(
            True,
            {
                "position": obs.position.tolist(),
                "pixel": list(obs.pixel),
                "pixels": obs.pixels,
                "outline": outline,
            },
        )

    def _measure_target(self, u: int, v: int) -> Reply:
        """The target: the block placed on the tower's top by the operator and clicked."""
        from .robot.tracker import Tracker, TrackerError

        try:
            target = (
                Tracker(self.settings.block.edge, self.tracker.settings)
                .seed(self.robot.camera.latest(), u, v)
                .position
            )
        except TrackerError as e:  # a fact of the frame, not of the request's form
            return _error(409, str(e))
        self.store.update(target=target.tolist())
        self.store.event("target", target=target.tolist(), pixel=[u, v])
        return Reply(True, {"target": target.tolist()})

    def _detect(self) -> Reply:
        """The tower found in the current depth frame (``robot/scene.py``); nothing is stored."""
        from .robot.scene import detect_tower, table_plane

        clock = self.robot.clock  # a frame taken now (the simulation's stands still when idle)
        clock.sleep_until(clock.now() + 0.1)
        frame = self.robot.camera.latest()
        try:
            plane = table_plane(frame)
        except ValueError as e:
            return _error(409, str(e))
        held = None  # the held block, where the tracker sees it from its seed
        if self.tracker.seeded:
            self.tracker.forget()
            held = self.tracker.track(frame).position
        blocks = detect_tower(frame, self.settings.block.edge, plane, held)
        return Reply(
            True,
            {
                "obstacles": [
                    {**b.as_dict(), "pixel": frame.intrinsics.project(b.center).tolist()}
                    for b in blocks
                ],
                "table": {"normal": plane.normal.tolist(), "offset": plane.offset},
                "held": None if held is None else held.tolist(),  # left out: not the tower's
                "frame": frame.index,
            },
        )

    def _capture(self, args: dict) -> Reply:
        """x_0 from the tracker at the start pose. The target: ``args['target']``, else the one
        measured by clicking the block on the tower (``_measure_target``), else (simulation
        only) by putting the block on the tower's top and tracking it there. Obstacles: a list
        of centres, or (simulation) the tower's blocks for setup 2."""
        from .robot.tracker import Tracker, TrackerError

        measured = self.store.session().target
        if not self.robot.ground_truth and args.get("obstacles") is True:
            return _error(
                409, "on the real arm give the obstacles as a list of centres (camera frame, m)"
            )
        r, arm = self.robot, self.robot.arm
        self._up = None  # the table is fitted again for the new capture's forecasts
        arm.close_gripper()
        arm.move_to(self.task.start_pulses(self.settings), self.episode.ramp)
        if self.robot.ground_truth:  # the ramp from the rest pose may pass through a tall tower
            r.rebuild_tower()
        r.clock.sleep_until(r.clock.now() + self.episode.observe)
        if arm.estopped:  # came during the observe wait: the arm already holds
            return self._cut()
        self.tracker.forget()
        obs = self.tracker.track(r.camera.latest())
        if not obs.ok:
            return _error(409, f"cannot see the block at the start pose: {obs.reason}")
        x0 = obs.position
        if args.get("target") is not None:
            target = np.asarray(args["target"], float)
        elif measured is not None and not self.robot.ground_truth:
            target = np.asarray(measured, float)
        else:
            r.place_block(self.task.target_position(self.settings))
            r.clock.sleep_until(r.clock.now() + 0.3)
            try:
                target = (
                    Tracker(self.settings.block.edge, self.tracker.settings)
                    .seed(r.camera.latest(), *r.block_pixel())
                    .position
                )
            except TrackerError as e:
                return _error(409, f"cannot see the block on the tower: {e}")
            finally:
                arm.close_gripper()
        with_obstacles = args.get("obstacles")
        if with_obstacles is None:
            with_obstacles = self.task.setup == 2 and self.robot.ground_truth
        if isinstance(with_obstacles, list):
            centres = [list(map(float, c)) for c in with_obstacles]
        else:
            centres = (
                [r.to_camera(c).tolist() for c in self.task.obstacles(self.settings)]
                if with_obstacles
                else []
            )
        self.store.update(start_state=x0.tolist(), target=target.tolist(), obstacles=centres)
        self.learner = self._rebuild_learner(self.store.session())
        self._warm()
        self.store.event("capture", start_state=x0.tolist(), target=target.tolist())
        return Reply(
            True, {"start_state": x0.tolist(), "target": target.tolist(), "obstacles": centres}
        )

    def _survey(self) -> Reply:
        """The camera's pose in the arm's frame, measured by carrying the held block through
        the survey's poses (``robot/survey.py``; ``stop`` ends it between poses, e-stop in the
        driver). Stored in the session's config (``camera_pose``) only once it is fitted; a
        captured session's learner is built again on it."""
        from .robot.survey import CameraPose, run_survey

        r, ep = self.robot, self.episode
        self.stop.clear()  # a stop sent before the survey is not for it
        r.arm.close_gripper()
        try:
            survey = run_survey(
                r.arm,
                r.camera,
                r.clock,
                self.tracker,
                self.task,
                self.settings,
                ep.ramp,
                ep.observe,
                stop=self.stop.is_set,
            )
        except (ValueError, InterruptedError) as e:  # too few poses seen, or stopped
            if r.arm.estopped or self.line.estop.is_set():  # e-stop sets stop too
                return self._cut()
            return _error(409, f"survey: {e}")
        report = survey.report(CameraPose.of_settings(self.settings))
        row = self.store.session()
        self.store.update(config={**row.config, "camera_pose": report})
        short = {k: v for k, v in report.items() if k != "residuals_m"}
        self.store.event("camera_survey", **short)
        if row.start_state is not None and row.target is not None:
            self.learner = self._rebuild_learner(self.store.session())
            self._warm()
        return Reply(True, report)

    # -- jobs --------------------------------------------------------------------------------
    def _run_job(self, job) -> None:
        self.job_id, self._job_start, self._searched = job.id, time.monotonic(), False
        self.stop.clear()
        status, error = "done", None
        try:
            if self.line.estop.is_set() or self.store.session().estop:
                raise RuntimeError("e-stop is active")
            if job.kind == "random_trial":
                self._trial(job, None, "random")
            elif job.kind == "learn":
                for i in range(int(job.params.get("iterations", 1))):
                    self.store.progress(job.id, iteration=i, phase="model")
                    self._warmed(job)
                    self._learn_iteration(job)
            elif job.kind == "test":
                self._warmed(job)
                self._gate(self._forecast(job), accepted=bool(job.params.get("accept_risk")))
                for _ in range(int(job.params.get("runs", 1))):
                    self._trial(job, self.learner.policy, "test")
            else:
                raise ValueError(f"unknown job kind {job.kind!r}")
        except (JobCancelled, EStopped):
            status = "cancelled"
        except ServiceGone as e:
            status, error = "interrupted", str(e)
        except RiskRefused as e:
            status, error = "failed", str(e)
        except Exception as e:
            status, error = "failed", f"{type(e).__name__}: {e}"
            traceback.print_exc()
        finally:
            self.job_id = None
        if status == "cancelled" and self.leaving:  # the trial ended because of it
            status, error = "interrupted", self.leaving
        self.store.finish(job.id, status, error)

    def _check(self, job) -> None:
        self.service()
        if self.leaving:
            raise ServiceGone(self.leaving)
        if self.line.estop.is_set():
            raise JobCancelled()
        if self.store.cancel_requested(job.id):
            raise JobCancelled()

    def _learn_iteration(self, job) -> None:
        def progress(restart, iteration, J):
            if not self._searched:  # the job's first L-BFGS iteration (pilco-lab bench service)
                self._searched = True
                self.store.progress(job.id, first_search_s=time.monotonic() - self._job_start)
            self.store.progress(job.id, phase="policy", optimisation_iteration=iteration, J=J)
            try:
                self._check(job)
            except JobCancelled:
                self._cancelled_in_search = True
                return True
            return False

        # accept_risk covers only the refused policy the operator was shown, never a new one
        accepted = self._pending is not None and bool(job.params.get("accept_risk"))
        if self._pending is not None:  # the refused policy, on the same data: run it as forecast
            prediction, self._pending = self._pending, None
        else:
            self._cancelled_in_search = False
            prediction = pilco_rig.improve(self.learner, progress)
            if self._cancelled_in_search:
                raise JobCancelled()
        try:
            self._gate(self._forecast(job, prediction), accepted)
        except RiskRefused:
            self._pending = prediction
            raise
        self._trial(job, self.learner.policy, "policy", prediction=prediction)

    # -- the forecast (server/forecast.py) ------------------------------------------------------
    def _risk_limit(self) -> float | None:
        """The real arm's largest accepted collision probability (None: the simulation)."""
        hardware = self.store.session().config.get("hardware")
        if self.robot.ground_truth or hardware is None:
            return None
        from .robot.hardware import HardwareSettings

        return HardwareSettings.model_validate(hardware).max_collision_risk

    def _forecast(self, job=None, prediction=None) -> dict:
        """The forecast of the current policy's next trial (stored in the job's progress)."""
        if self.learner is None:
            raise RuntimeError("capture the start state and target first")
        self._warmed()
        if prediction is None and self.learner.model is None:
            self.learner.fit_model()
        row = self.store.session()
        if self._up is None:
            self._up = pilco_rig.table_up(self.robot.camera.latest())
        tower = pilco_rig.tower_of(
            self.task, self.settings.block.edge, row.target, row.obstacles, self._up
        )
        f = pilco_rig.trial_forecast(self.learner, tower, prediction).as_dict()
        out = {**f, "max_collision_risk": self._risk_limit(), "pending": self._pending is not None}
        if job is not None:
            self.store.progress(job.id, forecast=out)
            self._told = {
                k: out[k] for k in ("distance_cm", "cost", "collision_probability", "risky_steps")
            }
        return out

    def _forecast_reply(self) -> Reply:
        if self.learner is None:
            return _error(409, "capture the start state and target first")
        if not self.learner.trials:
            return _error(409, "run the random trial first")
        return Reply(True, self._forecast())

    def _gate(self, forecast: dict, accepted: bool) -> None:
        """On the real arm, refuse a policy trial whose probability of entering the tower is
        above the session's ``max_collision_risk``, or unknown, unless the operator accepted
        the risk of this very policy (a test job's, or a learn job's pending one)."""
        limit = forecast["max_collision_risk"]
        if limit is None or accepted:
            return
        p = forecast["collision_probability"]
        if p is None or p > limit:
            said = "unknown (the table is not in view)" if p is None else f"{p:.0%}"
            raise RiskRefused(
                f"refused: the forecast collision probability is {said}, above the limit of "
                f"{limit:.0%}; run it with accept_risk to go ahead"
            )

    def _trial(self, job, policy, kind: str, prediction=None) -> None:
        if self.learner is None:
            raise RuntimeError("capture the start state and target first")
        if not self.tracker.seeded:
            raise RuntimeError("the tracker is not seeded")
        self._check(job)
        r = self.robot
        t_start = time.time()

        self._thumbs: list[bytes] = []
        self.store.progress(job.id, phase="ramp", step=0, steps=self.episode.horizon)

        def on_step(k, frame, obs):
            self._write_jpeg(frame)
            self._thumbs.append(_thumbnail(frame))
            self.store.progress(
                job.id,
                phase="trial",
                step=k,
                steps=self.episode.horizon,
                tracked=obs.ok,
                lost_reason=obs.reason,
                pixel=list(obs.pixel) if obs.ok else None,
            )
            self.service()

        record = pilco_rig.trial(
            r,
            self.tracker,
            self.task,
            self.episode,
            policy,
            kind=kind,
            rng=self.rng,
            stop=self.stop,
            on_step=on_step,
            model=self.learner.model if policy is not None else None,
        )
        self._commit_trial(job, record, t_start, prediction)
        if self.leaving:
            raise ServiceGone(self.leaving)
        failure = [line for line in record.lost if "driver error" in line]
        if failure and not r.arm.estopped:
            raise RuntimeError(f"the trial was cut short and kept as incomplete: {failure[0]}")
        if not record.complete:
            raise JobCancelled()

    def _commit_trial(self, job, record, t_start: float, prediction) -> None:
        truth = self.robot.target_state() if self.robot.ground_truth else None
        out = pilco_rig.outcome(record, self.learner, truth, self.episode.model_controls)
        covered = None
        if prediction is not None and self.learner.model is not None:
            noise = self.learner.model.noise_std**2  # the observed state's predicted spread
            covered = pilco_rig.coverage(record.states[1:], prediction[0], prediction[1], noise)
        told, self._told = self._told, None
        index = self.store.commit_trial(
            job.id, record, t_start, out, prediction, self.learner, covered, told
        )
        frames = self.dir / "trials" / str(index)  # the replay's thumbnails, step by step
        frames.mkdir(parents=True, exist_ok=True)
        for k, jpeg in enumerate(self._thumbs):
            (frames / f"{k}.jpg").write_bytes(jpeg)
        if record.kind != "test":
            controls = record.model_controls(self.episode.model_controls)
            self.learner.add_trial(record.states, controls)
            self._pending = None

    # -- database helpers ----------------------------------------------------------------------
    def _write_jpeg(self, frame) -> None:
        import cv2

        ok, buf = cv2.imencode(".jpg", frame.rgb[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, 80])
        if ok:
            tmp = self.dir / "latest.jpg.tmp"
            tmp.write_bytes(buf.tobytes())
            os.replace(tmp, self.dir / "latest.jpg")


def _thumbnail(frame, width: int = 160) -> bytes:
    """A small JPEG of a trial step's camera frame (the dashboard's replay)."""
    import cv2

    h, w = frame.rgb.shape[:2]
    small = cv2.resize(frame.rgb, (width, round(h * width / w)), interpolation=cv2.INTER_AREA)
    ok, buf = cv2.imencode(".jpg", small[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, 70])
    return buf.tobytes() if ok else b""


def main(session_id: int, db_path: str, data_dir: str, conn, line: SafetyLine) -> None:
    """The worker process's entry point."""
    try:
        worker = Worker(session_id, db_path, data_dir, conn, line)
    except Exception as e:
        conn.send(
            (0, Reply(False, {"detail": f"worker failed to start: {type(e).__name__}: {e}"}, 500))
        )
        raise
    conn.send((0, Reply(True, {"ready": True})))
    worker.run()
