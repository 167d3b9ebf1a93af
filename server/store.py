"""The session worker's storage: every read and write of one session's rows, each in its own
transaction, and the trial with its prediction and snapshots committed whole."""

from __future__ import annotations

from datetime import UTC, datetime

from sqlmodel import Session, select

from learner.loop import jsonable

from .db import (
    JobRow,
    ModelSnapshotRow,
    PolicySnapshotRow,
    PredictionRow,
    SessionRow,
    TrialRow,
    add_event,
    arr,
    next_trial_index,
    unarr,
    utcnow,
)
from .rules import JobStatus


class SessionStore:
    def __init__(self, engine, session_id: int):
        self.engine, self.session_id = engine, session_id

    def session(self) -> SessionRow:
        with Session(self.engine) as db:
            return db.get(SessionRow, self.session_id)

    def update(self, **values) -> None:
        with Session(self.engine) as db:
            row = db.get(SessionRow, self.session_id)
            for k, v in values.items():
                setattr(row, k, v)
            db.add(row)
            db.commit()

    def event(self, kind: str, **payload) -> None:
        with Session(self.engine) as db:
            add_event(db, self.session_id, kind, **payload)
            db.commit()

    def trial_count(self) -> int:
        with Session(self.engine) as db:
            q = select(TrialRow.id).where(TrialRow.session_id == self.session_id)
            return len(db.exec(q).all())

    # -- jobs ----------------------------------------------------------------------------------
    def claim(self) -> JobRow | None:
        """The oldest queued job of the session, marked running."""
        with Session(self.engine) as db:
            job = db.exec(
                select(JobRow)
                .where(JobRow.session_id == self.session_id, JobRow.status == JobStatus.queued)
                .order_by(JobRow.id)
            ).first()
            if job is None:
                return None
            job.status, job.started = JobStatus.running, utcnow()
            db.add(job)
            db.commit()
            db.refresh(job)
            return job

    def cancel_requested(self, job_id: int) -> bool:
        """The job was cancelled, or the session e-stopped, through the database."""
        with Session(self.engine) as db:
            job, row = db.get(JobRow, job_id), db.get(SessionRow, self.session_id)
            return bool(job.params.get("cancel")) or row.estop

    def progress(self, job_id: int, **progress) -> None:
        with Session(self.engine) as db:
            row = db.get(JobRow, job_id)
            row.progress = {**row.progress, **jsonable(progress)}
            db.add(row)
            db.commit()

    def finish(self, job_id: int, status: str, error: str | None) -> None:
        with Session(self.engine) as db:
            row = db.get(JobRow, job_id)
            row.status, row.error, row.finished = status, error, utcnow()
            db.add(row)
            add_event(db, self.session_id, "job", id=job_id, status=status, error=error)
            db.commit()

    # -- the learner's data ----------------------------------------------------------------------
    def lineage_data(self, row: SessionRow, controls: str = "sent"):
        """The trials that train this session's learner, oldest ancestor first (transfer), as
        ``(states, controls, excluded)`` with the ``controls`` its model learns from (as sent
        for a trial stored without the policy's outputs), and the lineage's latest policy
        snapshot's params."""
        trials, snap = [], None
        with Session(self.engine) as db:
            lineage = [row]
            while lineage[-1].parent_id is not None:
                lineage.append(db.get(SessionRow, lineage[-1].parent_id))
            for r in reversed(lineage):
                q = select(TrialRow).where(TrialRow.session_id == r.id).order_by(TrialRow.index)
                trials += [
                    (unarr(t.states), _model_controls(t, controls), t.excluded)
                    for t in db.exec(q)
                    if t.kind != "test"
                ]
                snap = (
                    db.exec(
                        select(PolicySnapshotRow)
                        .where(PolicySnapshotRow.session_id == r.id)
                        .order_by(PolicySnapshotRow.trial_index.desc())
                    ).first()
                    or snap
                )
        return trials, None if snap is None else snap.params

    def commit_trial(
        self,
        job_id: int,
        record,
        t_start: float,
        out,
        prediction,
        learner,
        coverage: float | None = None,
        forecast: dict | None = None,
    ) -> int:
        """The trial, its prediction, the model and policy it ran with: one transaction."""
        with Session(self.engine) as db:
            index = next_trial_index(db, self.session_id)
            predicted = None if prediction is None else float(sum(prediction[2]))
            db.add(
                TrialRow(
                    session_id=self.session_id,
                    index=index,
                    kind=record.kind,
                    job_id=job_id,
                    started=datetime.fromtimestamp(t_start, UTC),
                    finished=datetime.now(UTC),
                    complete=record.complete,
                    states=arr(record.states),
                    controls=arr(record.controls),
                    wanted=arr(record.wanted),
                    state_times=arr(record.state_times),
                    control_times=arr(record.control_times),
                    true_states=arr(record.true_states),
                    lost=record.lost,
                    cost=out.cost,
                    predicted_cost=predicted,
                    distance_cm=out.distance_cm,
                    collisions=record.collisions,
                    deposit=record.deposit,
                    tower_displaced=record.tower_displaced,
                    coverage=coverage,
                    forecast=forecast,
                )
            )
            if prediction is not None:
                db.add(
                    PredictionRow(
                        session_id=self.session_id,
                        trial_index=index,
                        means=arr(prediction[0]),
                        covs=arr(prediction[1]),
                        costs=arr(prediction[2]),
                    )
                )
            if learner.model is not None and record.kind == "policy":
                m = learner.model
                db.add(
                    ModelSnapshotRow(
                        session_id=self.session_id,
                        trial_index=index,
                        kind=type(m).__name__,
                        n=len(m.X),
                        log_hyp=arr(m.log_hyp),
                        noise_std=arr(m.noise_std),
                        snr=arr(m.snr),
                    )
                )
            if record.kind == "policy":
                history = learner.last_search.history if learner.last_search else []
                db.add(
                    PolicySnapshotRow(
                        session_id=self.session_id,
                        trial_index=index,
                        kind=learner.policy.kind,
                        params=jsonable(learner.policy.to_dict()),
                        history=[float(h) for h in history],
                    )
                )
            add_event(
                db,
                self.session_id,
                "trial",
                index=index,
                trial_kind=record.kind,
                distance_cm=out.distance_cm,
                collisions=record.collisions,
                deposit=record.deposit,
            )
            db.commit()
        return index


def _model_controls(t: TrialRow, which: str):
    """A stored trial's controls as ``EpisodeSettings.model_controls`` names them."""
    return unarr(t.wanted if which == "wanted" and t.wanted is not None else t.controls)
