"""Service settings (pydantic-settings): defaults, then ``PILCO_*`` environment variables, then
the ``pilco-lab serve`` flags. Snapshotted into the start-up log."""

from __future__ import annotations

import ipaddress
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field
from pydantic_settings import BaseSettings, SettingsConfigDict

from .robot.config import Baud, Driver


class LearnerBudget(BaseModel):
    """The policy search's and the model fit's budgets of a session; unset fields take the
    learner's defaults (``learner.LearnerConfig``, which every saved model snapshot records
    in full). Smaller budgets are for a quick look at the plumbing, not for the paper's
    numbers (docs/experiments.md measured the defaults)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    policy_maxiter: int | None = Field(
        None, ge=1, le=2000, description="L-BFGS-B iterations per policy search"
    )
    restarts: int | None = Field(None, ge=0, le=20, description="searches from perturbed starts")
    gp_maxiter: int | None = Field(
        None, ge=1, le=5000, description="L-BFGS-B iterations of the GP fit"
    )
    stall_restarts: int | None = Field(
        None, ge=0, le=20, description="searches from the initial policy when one stalls"
    )

    def changes(self) -> dict[str, int]:
        """The fields set, as ``pilco_rig.default_learner_config``'s changes."""
        return self.model_dump(exclude_none=True)


class ServiceSettings(BaseSettings):
    model_config = SettingsConfigDict(
        env_prefix="PILCO_", env_nested_delimiter="__", extra="ignore"
    )

    host: str = Field("127.0.0.1", description="address the API binds to")
    port: int = Field(8000, description="API and dashboard port")
    viser_port: int = Field(8080, description="port of the 3-D view (viser)")
    data: Path = Field(Path("data"), description="where the service keeps its files")
    db: Path | None = Field(None, description="SQLite database (default: <data>/pilco.db)")
    driver: Driver = Field("sim", description="default driver of new sessions")
    serial: str = Field("/dev/ttyUSB0", description="the SSC-32's serial port (real arm)")
    baud: Baud = Field(9600, description="the SSC-32's baud rate")
    camera: str = Field(
        "openni",
        description="the real arm's depth camera: realsense[:serial],"
        " openni[:uri or file.oni], replay:<frames.npz>",
    )
    calibration: Path | None = Field(
        None, description="the arm's calibration file (default: <data>/calibration/lynx.json)"
    )
    token: str | None = Field(None, description="bearer token; required when not on loopback")
    allowed_hosts: list[str] = Field(
        [],
        description="Host names the service answers to "
        "besides its bound address (and, on loopback, localhost); "
        "bound to 0.0.0.0 with none given, any name",
    )
    allowed_origins: list[str] = Field(
        [],
        description="origins besides the service's own whose "
        "pages may call the API (CORS), e.g. "
        "http://localhost:8888 for a notebook",
    )
    max_workers: int = Field(
        4,
        ge=1,
        le=64,
        description="session workers at once (each holds a simulation, a renderer and a "
        "learner: about one core while it learns)",
    )
    max_body_bytes: int = Field(
        1 << 20, ge=1024, description="largest request body (413); imports take up to 256 MiB"
    )
    learner: LearnerBudget = Field(
        LearnerBudget(),
        description="budgets of new sessions that set none (PILCO_LEARNER__POLICY_MAXITER=30)",
    )
    web: Path = Field(
        Path(__file__).resolve().parent.parent / "web", description="the dashboard's static files"
    )

    @property
    def db_path(self) -> Path:
        return self.db if self.db is not None else self.data / "pilco.db"

    @property
    def calibration_path(self) -> Path:
        return self.calibration or self.data / "calibration" / "lynx.json"

    @property
    def loopback(self) -> bool:
        if self.host == "localhost":
            return True
        try:
            return ipaddress.ip_address(self.host).is_loopback
        except ValueError:
            return False

    @property
    def needs_token(self) -> bool:
        return not self.loopback
