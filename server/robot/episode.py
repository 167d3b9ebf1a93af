"""One trial on any driver: move to the start pose, observe, then at the control rate track
the block, apply the policy to the tracked state and command the arm; open the gripper at T,
let the block settle, and return everything that happened, with the times it really happened.

A random trial (the paper's first) applies a random walk of pulse widths from the start pose,
within the servo limits; it needs no state, so it goes on while the block is hidden. When the
tracker loses the block in a policy trial the arm holds its last command (the policy has no
state to act on), or, given an ``estimate`` of the next state from a state and a command (the
dynamics model's, ``EpisodeSettings.when_lost``), the policy acts on that estimate from the
last state it acted on (dead reckoning). A lost step's state is NaN either way; the learner
drops such steps. A
stop request (anything with ``is_set()``) ends the trial within one control period with the arm
holding its pose and the state at that moment recorded; the trial is then marked incomplete
but kept.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike

from .base import Arm, Camera, Clock, DriverError, Frame, GroundTruth
from .config import EpisodeSettings
from .tracker import Observation, Tracker

Policy = Callable[[np.ndarray], np.ndarray]


class Stop(Protocol):
    def is_set(self) -> bool: ...


@dataclass
class TrialRecord:
    kind: str  # "random", "policy" or "test"
    states: np.ndarray  # (T+1, 3) tracked block centre, camera frame (m); NaN where lost
    controls: np.ndarray  # (T, 4) pulse widths as sent (ms)
    state_times: np.ndarray  # (T+1,) capture times of the frames the states came from (s)
    control_times: np.ndarray  # (T,) when each command was sent (s)
    start_time: float
    end_time: float
    complete: bool  # False when stopped early
    lost: list[str] = field(default_factory=list)  # "step k: reason" for every lost step
    true_states: np.ndarray | None = None  # (T+1, 3) the truth at those frames (simulation)
    collisions: int | None = None  # arm or held block hitting the tower (simulation)
    deposit: bool | None = None  # the released block rests on the tower (simulation)
    tower_displaced: bool | None = None  # a tower block moved > 3 mm or 3 deg (simulation)
    tilt_deg: float | None = None  # the held block's tilt from level at T (simulation)
    clamped: int = 0  # steps whose command the driver's limits cut
    wanted: np.ndarray | None = None  # (T, 4) the policy's outputs before the driver's limits

    def model_controls(self, which: str = "sent") -> np.ndarray:
        """The controls a model learns from (``EpisodeSettings.model_controls``): as sent,
        or as the policy wanted them (as sent where a record has no ``wanted``)."""
        return self.wanted if which == "wanted" and self.wanted is not None else self.controls


def random_walk(
    start: ArrayLike, rng: np.random.Generator, step: float, lo: float, hi: float
) -> Policy:
    u = np.array(start, float)

    def policy(_x: np.ndarray) -> np.ndarray:
        nonlocal u
        u = np.clip(u + rng.normal(0.0, step, len(u)), lo, hi)
        return u

    return policy


def run_trial(
    arm: Arm,
    camera: Camera,
    clock: Clock,
    tracker: Tracker,
    start_pulses: ArrayLike,
    settings: EpisodeSettings,
    policy: Policy | None = None,
    *,
    kind: str | None = None,
    rng: np.random.Generator | None = None,
    stop: Stop | None = None,
    truth: GroundTruth | None = None,
    on_step: Callable[[int, Frame, Observation], object] | None = None,
    estimate: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
) -> TrialRecord:
    """Run one trial. ``policy=None`` is a random trial. ``truth`` (optional) is a simulation
    that knows ``true_state(frame)``, ``collisions_since(t)``, ``deposit_success()``,
    ``tower_displaced()`` and ``block_tilt()``.
    The simulation's tower is rebuilt at the start pose, before x_0 is observed.
    ``stop`` is anything with ``is_set()`` (a ``threading.Event``, a ``safety.Flag``);
    ``on_step(k, frame, observation)`` is called after each observation (live views);
    ``estimate(x, u)``: the state one step after x under command u (the controls the model
    learns from, ``settings.model_controls``), for the steps where the block is lost."""
    kind = kind or ("random" if policy is None else "policy")
    blind = policy is None  # the random walk needs no state: it goes on while the block is lost
    if policy is None:
        rng = rng or np.random.default_rng()
        lim = arm.limits
        policy = random_walk(start_pulses, rng, settings.random_step, lim.u_min, lim.u_max)
    stop = stop or threading.Event()
    dt = 1.0 / settings.rate
    T = settings.horizon
    t_begin = clock.now()
    states, s_times, trues, controls, wanted, c_times, lost = [], [], [], [], [], [], []
    complete = True
    clamped = 0
    acted = None  # the state the policy last acted on
    try:
        arm.close_gripper()
        arm.move_to(start_pulses, settings.ramp)
        if truth is not None:
            truth.rebuild_tower()
        clock.sleep_until(clock.now() + settings.observe)
    except DriverError as e:  # e-stopped (or gone) on the way to the start pose: keep step 0
        lost.append(f"start: driver error: {e}")
        complete = False
    tracker.forget()
    t0 = clock.now()
    last_index = None
    for k in range(T + 1):
        if complete:
            clock.sleep_until(t0 + k * dt)
        if stop.is_set() or not complete:  # hold, and record where the last command left it
            complete = False
            arm.stop()
        frame = camera.latest()
        if frame.index == last_index:
            lost.append(f"step {k}: no new camera frame since the last step")
        last_index = frame.index
        obs = tracker.track(frame)
        if on_step is not None:
            on_step(k, frame, obs)
        states.append(obs.position if obs.ok else np.full(3, np.nan))
        s_times.append(frame.timestamp)
        if truth is not None:
            trues.append(truth.true_state(frame))
        if not obs.ok:
            lost.append(f"step {k}: {obs.reason}")
        if k == T or not complete:
            break
        try:
            x = obs.position
            if x is None and not blind and estimate is not None and acted is not None:
                last = wanted if settings.model_controls == "wanted" else controls
                x = np.asarray(estimate(acted, np.asarray(last[-1])), float)  # dead reckoning
            if x is not None or blind:
                x = x if x is not None else np.full(3, np.nan)
                w = np.asarray(policy(x), float)
                u = arm.send(w, settings.command_duration)
                clamped += int(np.max(np.abs(np.asarray(u) - w)) > 1e-9)
                acted = x
            else:  # hold: there is no state to act on (move_to has set last_command)
                assert arm.last_command is not None
                w = np.array(arm.last_command, float)
                u = arm.send(w, settings.command_duration)
        except DriverError as e:  # the hardware went away: keep what was recorded
            lost.append(f"step {k}: driver error: {e}")
            complete = False
            break
        controls.append(u)
        wanted.append(w)
        c_times.append(clock.now())
    tilt = truth.block_tilt() if truth is not None else None
    if complete:
        arm.open_gripper()
        clock.sleep_until(clock.now() + settings.settle)
    n = min(len(controls), len(states) - 1)  # a stopped trial ends on its last state
    return TrialRecord(
        kind=kind,
        states=np.array(states).reshape(-1, 3)[: n + 1],
        controls=np.array(controls).reshape(-1, 4)[:n],
        state_times=np.array(s_times)[: n + 1],
        control_times=np.array(c_times)[:n],
        start_time=t_begin,
        end_time=clock.now(),
        complete=complete,
        lost=lost,
        true_states=np.array(trues).reshape(-1, 3)[: n + 1] if truth is not None else None,
        collisions=truth.collisions_since(t0) if truth is not None else None,
        deposit=truth.deposit_success() if truth is not None and complete else None,
        tower_displaced=truth.tower_displaced() if truth is not None else None,
        tilt_deg=tilt,
        clamped=clamped,
        wanted=np.array(wanted).reshape(-1, 4)[:n],
    )
