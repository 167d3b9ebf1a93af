"""Jobs: the random trial, learning iterations and test runs; their progress, cancel and
resume."""

from __future__ import annotations

from fastapi import APIRouter, Depends, HTTPException
from sqlmodel import Session, select

from ...db import JobRow, TrialRow, add_event
from ...rules import ACTIVE, Action, JobKind, JobStatus
from .. import schemas
from ..deps import DB, Ctx, Refused, Row, ask, auth, job_row, refuse_if_blocked, start_worker

router = APIRouter(prefix="/api", tags=["jobs"], dependencies=[Depends(auth)])


def queue_job(ctx, d: Session, session_id: int, kind: JobKind, params: dict, **event) -> JobRow:
    """Start the session's worker (503 stores nothing), then queue the job and wake the
    worker: it claims the job itself."""
    worker = start_worker(ctx, session_id)
    job = JobRow(session_id=session_id, kind=kind, params=params)
    d.add(job)
    add_event(d, session_id, "job", status="queued", job=kind, **event)
    d.commit()
    d.refresh(job)
    worker.wake()
    return job


@router.get("/sessions/{session_id:int}/forecast", response_model=schemas.ForecastPublic)
def get_forecast(row: Row, ctx: Ctx):
    """The forecast of the policy that runs next: a test run's, or the next learning
    iteration's where the last one was refused (``pending``); otherwise the current policy's,
    which the next learning iteration improves first."""
    return ask(ctx, row.id, "forecast")


def refuse_if_risky(ctx, row, kind: JobKind) -> None:
    """The real arm: a policy trial whose forecast is above the session's limit is refused
    here, with the forecast, before anything is stored. A learn job is checked here when it
    would run a refused policy, otherwise by its worker after the policy search."""
    if row.driver == "sim" or kind == JobKind.random_trial:
        return
    f = ask(ctx, row.id, "forecast")
    if kind == JobKind.learn and not f["pending"]:
        return
    p, limit = f["collision_probability"], f["max_collision_risk"]
    if limit is not None and (p is None or p > limit):
        said = "unknown (the table is not in view)" if p is None else f"{p:.0%}"
        raise Refused(
            409,
            {
                "detail": f"the forecast collision probability is {said}, above the limit of "
                f"{limit:.0%}: send accept_risk to run it",
                "forecast": f,
            },
        )


@router.post("/sessions/{session_id:int}/jobs", status_code=201, response_model=schemas.JobPublic)
def create_job(body: schemas.JobCreate, row: Row, ctx: Ctx, d: DB):
    refuse_if_blocked(Action(body.kind), d, row)
    kind = JobKind(body.kind)
    if not body.accept_risk:
        refuse_if_risky(ctx, row, kind)
    params: dict = (
        {"iterations": body.iterations}
        if kind == JobKind.learn
        else ({"runs": body.runs} if kind == JobKind.test else {})
    )
    if body.accept_risk:
        params["accept_risk"] = True
    return queue_job(ctx, d, row.id, kind, params)


@router.get("/sessions/{session_id:int}/jobs", response_model=list[schemas.JobPublic])
def list_jobs(row: Row, d: DB):
    return d.exec(select(JobRow).where(JobRow.session_id == row.id).order_by(JobRow.id)).all()


@router.get("/jobs/{job_id:int}", response_model=schemas.JobPublic)
def get_job(job: JobRow = Depends(job_row)):
    return job


@router.post("/jobs/{job_id:int}/cancel", response_model=schemas.JobPublic)
def cancel_job(ctx: Ctx, d: DB, job: JobRow = Depends(job_row)):
    if job.status not in ACTIVE:
        raise HTTPException(409, f"job {job.id} is already {job.status}")
    if job.status == JobStatus.queued:
        job.status = JobStatus.cancelled
    job.params = {**job.params, "cancel": True}
    d.add(job)
    d.commit()
    d.refresh(job)
    ctx.manager.stop(job.session_id)
    return job


@router.post("/sessions/{session_id:int}/resume", status_code=201, response_model=schemas.JobPublic)
def resume(row: Row, ctx: Ctx, d: DB):
    """Continue the last interrupted job from the last committed trial: a learn job gets the
    iterations it had left, a trial job runs again if its trial was not committed."""
    refuse_if_blocked(Action.resume, d, row)
    last = d.exec(
        select(JobRow).where(JobRow.session_id == row.id).order_by(JobRow.id.desc())
    ).first()
    done = len(d.exec(select(TrialRow.id).where(TrialRow.job_id == last.id)).all())
    params = dict(last.params)
    params.pop("cancel", None)
    if last.kind == JobKind.learn:
        params["iterations"] = int(params.get("iterations", 1)) - done
    elif last.kind == JobKind.test:
        params["runs"] = int(params.get("runs", 1)) - done
    elif done:
        raise HTTPException(409, "the interrupted trial was committed: nothing to resume")
    if min(params.get("iterations", 1), params.get("runs", 1)) < 1:
        raise HTTPException(409, "the interrupted job had finished its trials")
    return queue_job(
        ctx, d, row.id, JobKind(last.kind), {**params, "resumes": last.id}, resumes=last.id
    )
