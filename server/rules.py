"""The session's rules, written once: which operator action the session's state refuses, and
why. The API answers 409 with ``blocked``'s reason, the worker checks the same rules before it
moves the arm, and the public session carries every action's reason so that the dashboard
shows them (``SessionPublic.blocked``) instead of deriving them again."""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum


class JobStatus(StrEnum):
    queued = "queued"
    running = "running"
    done = "done"
    failed = "failed"
    cancelled = "cancelled"
    interrupted = "interrupted"


ACTIVE = (JobStatus.queued, JobStatus.running)


class JobKind(StrEnum):
    random_trial = "random_trial"
    learn = "learn"
    test = "test"


class Action(StrEnum):
    capture = "capture"
    random_trial = "random_trial"
    learn = "learn"
    test = "test"
    move = "move"
    survey = "survey"
    confirm_limits = "confirm_limits"
    target = "target"
    stop = "stop"
    cancel = "cancel"
    resume = "resume"
    transfer = "transfer"


@dataclass(frozen=True)
class Facts:
    """What the rules look at; ``job`` is the queued or running job, as "job 3 (learn) is
    running", or None."""

    estop: bool
    job: str | None
    real: bool  # the real arm (its limits are confirmed; its target is measured by a click)
    limits_confirmed: bool
    seeded: bool
    target: bool  # a target measured, or given with the request
    captured: bool  # start state and target
    has_data: bool  # trials of this session or of its transfer sources
    last_job_interrupted: bool = False
    top_block: bool = False
    needs_survey: bool = False  # the kinematic prior takes the camera's pose from a survey


NOT_SEEDED = "the tracker is not seeded: seed the tracker by clicking the block"


def blocked(action: Action, f: Facts) -> str | None:
    """Why the session cannot do ``action`` now, or None."""
    if action in (Action.stop, Action.cancel):
        return None if f.job else "no job is running"
    if action == Action.target:  # the operator holds the block on the tower: no arm motion
        return f.job
    if action == Action.resume:  # a new job: e-stop refuses it too
        return (
            f.job
            or ("e-stop is active: clear it first" if f.estop else None)
            or (
                None
                if f.last_job_interrupted
                else "the last job was not interrupted: nothing to resume"
            )
        )
    if action == Action.transfer:
        return (
            f.job
            or (None if f.has_data else "nothing to transfer: the session has no trials")
            or ("B6 is the top of the tower: no next block" if f.top_block else None)
        )
    if f.estop:
        return "e-stop is active: clear it first"
    if f.job:
        return f.job
    if action == Action.confirm_limits:
        return None
    if f.real and not f.limits_confirmed:
        return (
            "confirm the workspace limits of the real arm first: GET, then POST .../limits/confirm"
        )
    if action == Action.move:
        return None
    if action == Action.survey:  # the arm carries the held block, the tracker follows it
        return None if f.seeded else NOT_SEEDED
    if f.real and not f.target:  # the operator's first step on the real arm
        return (
            "measure the target first: put the block on the tower's top, press 'measure "
            "target' and click it (POST .../target), or give 'target'"
        )
    if not f.seeded:
        return NOT_SEEDED
    if action == Action.capture:
        return (
            "survey the camera first (POST .../camera/survey): the session's kinematic prior "
            "sees the arm through the pose a survey measures"
            if f.needs_survey
            else None
        )
    if not f.captured:
        return "capture the start state and the target first"
    if action in (Action.learn, Action.test) and not f.has_data:
        return "run the random trial first"
    return None


def reasons(f: Facts) -> dict[str, str | None]:
    """Every action's reason (None: allowed), for the public session."""
    return {a.value: blocked(a, f) for a in Action}
