"""Typed, documented settings of the robot side (pydantic), snapshotted into every session.

Lengths in metres, pulse widths in milliseconds, times in seconds, angles in degrees. The
defaults describe the paper's setup: a Lynxmotion AL5D-like arm on a table, a foam-block tower
in front of it and a Kinect-like camera about 1.2 m away.
"""

from __future__ import annotations

from typing import ClassVar, Literal

from pydantic import BaseModel, ConfigDict, Field

Driver = Literal["sim", "lynx"]  # the MuJoCo arm, or the real one on an SSC-32
Baud = Literal[9600, 38400, 115200]  # the SSC-32's settable rates (no auto-baud)


class RemovedSetting(ValueError):
    """A stored snapshot holds a setting that was removed, with a value that no code runs now."""


class _Settings(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class ServoLimits(_Settings):
    """What every driver clamps a command to."""

    u_min: float = Field(0.75, description="smallest pulse width (ms)")
    u_max: float = Field(2.25, description="largest pulse width (ms)")
    max_step: float = Field(0.3, description="largest change of a pulse width per command (ms)")
    min_duration: float = Field(0.02, description="shortest duration of a command (s)")
    max_duration: float = Field(5.0, description="longest duration of a command (s)")


class ArmGeometry(_Settings):
    """The AL5D-like kinematic chain (defaults: the paper's arm)."""

    base_height: float = Field(0.068, description="table to shoulder axis (m)")
    upper_arm: float = Field(0.146, description="shoulder to elbow (m)")
    forearm: float = Field(0.187, description="elbow to wrist (m)")
    wrist_to_block: float = Field(0.090, description="wrist axis to the held block's centre (m)")


class ServoModel(_Settings):
    """Hobby servos (HS-485/645 class): position servos with play, a speed limit and jerk."""

    centre: float = Field(1.5, description="pulse width at the joint's zero angle (ms)")
    us_per_degree: float = Field(10.0, description="pulse width per degree (microseconds)")
    speed: float = Field(200.0, gt=0, description="speed limit under load (degrees per second)")
    deadband: float = Field(
        0.4, ge=0, description="setpoint changes smaller than this are ignored (deg)"
    )
    backlash: float = Field(
        1.2,
        ge=0,
        description="gear play: the output lags the motor by up to "
        "half of this, depending on direction (deg)",
    )
    jerk: float = Field(
        0.6,
        ge=0,
        description="std of the random error of each move (deg), drawn anew at every "
        "command; shoulder and elbow get twice this (vertical noise)",
    )
    repeatable: float = Field(
        1.5,
        ge=0,
        description="std of the repeatable landing error (deg): a fixed smooth function of "
        "the commanded angle (potentiometer nonlinearity, gear wear), the same every time the "
        "servo is sent there; shoulder and elbow get twice this",
    )
    repeatable_period: float = Field(
        20.0, gt=0, description="angle over which the repeatable error varies (deg)"
    )
    unit: int = Field(
        0, ge=0, description="which servo set (the repeatable errors' pattern; not the seed)"
    )
    stiffness: float = Field(6.0, gt=0, description="servo loop stiffness (N m / rad)")
    damping: float = Field(0.06, ge=0, description="servo loop damping (N m s / rad)")
    sway: float = Field(
        0.05,
        ge=0,
        description="std of random torque pulses that make the plastic "
        "arm swing (N m), applied every 0.1 s",
    )


class BlockSettings(_Settings):
    edge: float = Field(0.04, gt=0, description="foam block edge length (m)")
    mass: float = Field(0.01, gt=0, description="foam block mass (kg)")
    rgba: tuple[float, float, float, float] = Field(
        (0.95, 0.45, 0.05, 1.0), description="uniform block colour"
    )


class TowerSettings(_Settings):
    position: tuple[float, float] = Field(
        (0.15, 0.03), description="tower axis on the table, in the arm's frame (m)"
    )
    rgba: tuple[float, float, float, float] = Field(
        (0.15, 0.35, 0.85, 1.0), description="colour of the tower blocks"
    )


class CameraSettings(_Settings):
    """A Kinect-like RGB-D camera (640 x 480, about 525 px focal length)."""

    width: int = 640
    height: int = 480
    focal: float = Field(525.0, description="focal length (px)")
    position: tuple[float, float, float] = Field(
        (1.05, -0.55, 0.55), description="camera centre in the arm's frame"
    )
    look_at: tuple[float, float, float] = Field(
        (0.14, 0.02, 0.12), description="point on the optical axis"
    )
    rate: float = Field(30.0, description="frame rate (Hz)")
    delay: float = Field(0.045, description="capture-to-delivery latency (s)")
    jitter: float = Field(0.004, ge=0, description="std of the capture time around its tick (s)")
    baseline: float = Field(0.075, description="projector-camera baseline (m): quantisation")
    subpixel: float = Field(
        0.125,
        description="disparity resolution (px): depth steps of "
        "z^2 subpixel / (focal baseline), 1 cm at 2 m",
    )
    depth_noise: float = Field(
        1.425e-3,
        ge=0,
        description="depth noise std per z^2 (1/m): sigma_z = k z^2 (Khoshelham & Elberink)",
    )
    noise_patch: int = Field(
        8, description="depth noise is correlated over patches of this many pixels (block matching)"
    )
    dropout: float = Field(0.02, ge=0, le=1, description="fraction of pixels with no depth")
    rgb_noise: float = Field(3.0, ge=0, description="std of the colour noise (8-bit levels)")
    min_depth: float = Field(0.5, description="nearest measurable depth (m)")
    max_depth: float = Field(5.0, description="farthest measurable depth (m)")


class RigSettings(_Settings):
    """The rig's geometry and models: the arm, its servos and their limits, the block, the
    tower and the camera. The real arm uses the geometry, the limits and the block; the
    simulation all of it (stored in a session's config as ``sim``, its historical name)."""

    arm: ArmGeometry = ArmGeometry()
    servo: ServoModel = ServoModel()
    limits: ServoLimits = ServoLimits()
    block: BlockSettings = BlockSettings()
    tower: TowerSettings = TowerSettings()
    camera: CameraSettings = CameraSettings()
    shared_start: tuple[Literal[1, 2], ...] = Field(
        (1, 2),
        description="setups whose blocks all start at one pose, as the paper's (\"all "
        "controllers shared the same single random trial\"): setup 1 at B6's start, above the "
        "whole tower, setup 2 at B2's, below every tower's top (robot/tasks.py); the other "
        "setups start each block at the setup's offset from its own target",
    )
    start_clearance: float = Field(
        0.032,
        ge=0,
        description="the lowest start pose's block centre above that of a block at rest on "
        "the table, in the kinematics (m): the servos sag and land 1-2 cm below a low pose "
        "(setup 2's), so it is commanded this high to start with the block in the air",
    )
    timestep: float = Field(0.002, gt=0, description="physics time step (s)")

    #: Settings added after sessions were stored, with the value that keeps such a session as
    #: it was: before ``shared_start`` every block started at its own offset; before
    #: ``start_clearance`` the lowest start was commanded 1.2 cm up, and the block sat on the
    #: table there.
    ADDED_LATER: ClassVar[dict[str, object]] = {"shared_start": (), "start_clearance": 0.012}

    @classmethod
    def from_snapshot(cls, stored: dict[str, object]) -> RigSettings:
        """The rig of a stored session (its config's ``sim``)."""
        return cls.model_validate({**cls.ADDED_LATER, **stored})

    realtime: bool = Field(
        False,
        description="pace the simulation to the wall clock "
        "(a live demo); otherwise as fast as it runs",
    )


class EpisodeSettings(_Settings):
    """One trial: the paper's 2 Hz control for T = 5 s, then the gripper opens."""

    #: Fields added after sessions were first stored, with the value such a session ran with:
    #: its snapshot lacks them, and resuming it must not change its cost.
    ADDED_LATER: ClassVar[dict[str, float | str]] = {
        "aim_scale": 0.0,
        "aim_clearance": 0.0,
        "path_points": 0,
        "exploration": 0.0,
        "model_controls": "sent",
        "wrist": "free",
        "kinematic_prior_form": "linearized",
        "kinematic_prior": 0.0,
        "tower_penalty": "centres",
    }

    #: Fields removed since, with the value whose behaviour today's code keeps: a snapshot
    #: holding that value reads as today's settings. One holding another value ran with a
    #: cost that is gone: it cannot be resumed, and only read (its views, ``strict=False``).
    REMOVED: ClassVar[dict[str, object]] = {
        "path_combine": "mean",  # "peak", the soft maximum over a move: removed in 6c843c7
    }

    @classmethod
    def from_snapshot(cls, stored: dict[str, object], *, strict: bool = True) -> EpisodeSettings:
        """The settings of a stored session (its config's ``episode``). ``strict``: a removed
        setting with a value that today's code does not run raises ``RemovedSetting``."""
        gone = {k: v for k, v in stored.items() if k in cls.REMOVED and v != cls.REMOVED[k]}
        if gone and strict:
            raise RemovedSetting(
                "this snapshot ran with "
                + ", ".join(f"{k}={v!r}" for k, v in gone.items())
                + ", which today's code no longer runs (CHANGELOG.md): it can be read, not resumed"
            )
        kept = {k: v for k, v in stored.items() if k not in cls.REMOVED}
        return cls.model_validate({**cls.ADDED_LATER, **kept})

    rate: float = Field(2.0, gt=0, description="control rate (Hz)")
    horizon: int = Field(10, ge=1, description="control steps per trial (T = horizon / rate)")
    command_duration: float = Field(
        0.35,
        description="duration of each command (s; the "
        "SSC-32's T): shorter than the control "
        "period, so the arm arrives before the "
        "next observation",
    )
    ramp: float = Field(1.5, description="time to ramp to the start pose (s)")
    observe: float = Field(0.5, description="wait at the start pose before x_0 (s)")
    settle: float = Field(1.5, description="wait after opening the gripper (s)")
    random_step: float = Field(
        0.12, description="random trial: std of the pulse-width random walk per step (ms)"
    )
    tilt_scale: float = Field(
        0.08,
        ge=0,
        description="the cost's tilt coordinate: metres of distance per radian of the held "
        "block's tilt (the pitch the commanded pulses give the hand; 0.08: a 20 deg tilt costs "
        "as much as 2.8 cm off the target); 0: the paper's cost on the block's position alone",
    )
    aim_scale: float = Field(
        1.0,
        ge=0,
        description="the cost's aim coordinate: metres of distance per metre that the "
        "commanded pulses would hold the block above or below the target's height plus "
        "aim_clearance (the arm's kinematics, linearized at the target); it keeps the policy "
        "from pressing the block into the tower and landing it on the top face short of the "
        "target; 0: the paper's cost on the block's position (docs/experiments.md, the aim "
        "sweep)",
    )
    aim_horizontal: float = Field(
        0.0,
        ge=0,
        description="the cost's horizontal aim coordinates: metres of distance per metre that "
        "the commanded pulses would hold the block beside the target (the arm's kinematics, "
        "linearized at the target, arm frame); it gives the policy search a way to a pose the "
        "trials have not visited, and in setup 2 a straight way through the tower; it is only "
        "as right as the arm's kinematics are calibrated; 0: none, the default "
        "(docs/experiments.md, the eleventh sweep)",
    )
    kinematic_prior: float = Field(
        1.0,
        ge=0,
        le=1,
        description="the dynamics model's prior mean from the arm's kinematics: a step moves "
        "the block this fraction of the way to where the kinematics (kinematic_prior_form, in "
        "the camera's frame) put it for the command, and the GP learns what differs; where no "
        "trial went, the model then predicts what the kinematics say rather than no motion "
        "(docs/reproduction.md: every block learned in one or two trials); 0: a zero prior "
        "mean, as the paper",
    )
    kinematic_prior_form: Literal["linearized", "exact"] = Field(
        "exact",
        description="the kinematics of the dynamics model's prior mean (kinematic_prior > 0): "
        "'exact', the whole forward kinematics (a sum of sines of the pulses, whose moments "
        "under the predicted spread are closed-form), right wherever the servos hold their "
        "pose; 'linearized' at the target's pose, centimetres off far from it (sessions "
        "stored before the choice existed; docs/experiments.md, the fourteenth sweep)",
    )
    prior_camera: Literal["settings", "survey"] = Field(
        "settings",
        description="the camera pose (in the arm's frame) the kinematic prior sees the "
        "kinematics through: 'settings', CameraSettings' position and look_at (exact in the "
        "simulation); 'survey', the pose a survey of the arm measured (POST "
        ".../camera/survey, server/robot/survey.py), which the session then needs before its "
        "capture. The real arm always takes a survey's: its settings are typed by hand",
    )
    when_lost: Literal["hold", "model"] = Field(
        "hold",
        description="what a policy trial does while the tracker has lost the block: 'hold', "
        "the arm holds its last command (a pose that hides the block from the camera then "
        "hides it to the end); 'model', the policy acts on the dynamics model's estimate, "
        "one step on from the last state it acted on under the last command (dead reckoning)",
    )
    aim_clearance: float = Field(
        0.01,
        ge=0,
        description="the aim coordinate's goal above the target's height (m): the block "
        "should hover about half of it above the top face (the cost's two terms share it) and "
        "drops when released",
    )
    path_points: int = Field(
        2,
        ge=0,
        le=8,
        description="the tower's penalties are also charged at this many evenly spaced points "
        "of each move between two states (the arm moves straight between them; at 2 Hz the "
        "states alone can jump over a tower corner that the move clips), a step's penalty "
        "being the mean over them and the state; 0: at the states only, as the paper",
    )
    policy: Literal["linear", "rbf"] = Field(
        "linear",
        description="the policy's form: linear u = A x + b (the paper's, Sec. V) or the RBF "
        "policy (a GP mean over rbf_basis learnable basis functions, the original code's "
        "congp), both squashed into the servo limits and holding the start pose at first",
    )
    rbf_basis: int = Field(10, ge=1, le=100, description="the RBF policy's basis functions")
    wrist: Literal["free", "level"] = Field(
        "free",
        description="the wrist's pulse: free, the policy's fourth output (the paper's four "
        "pulse widths), or level: the policy outputs the base's, the shoulder's and the "
        "elbow's, and the wrist's follows them so that the commanded pose holds the block "
        "level (kinematics.level_map; the random trial still moves all four)",
    )
    initial_pose: Literal["start", "upright"] = Field(
        "start",
        description="the pose the first policy holds, where the first search and its stall "
        "rescues start: the trial's start pose, or setup 1's start, above the whole tower "
        "when setup 1 is in shared_start: the paper's psi = 0, the centre of its control "
        "range, read as its upright start",
    )
    exploration: float = Field(
        0.0,
        le=0,
        description="the policy search's optimism where the model is unsure (the original "
        "code's cost.expl, b): each target width's term of the objective adds b times its "
        "standard deviation under the predicted state (learner/cost.py, target_spread); "
        "predicted costs stay expected costs; 0: none, as the paper",
    )
    model_controls: Literal["sent", "wanted", "cut"] = Field(
        "cut",
        description="the controls the dynamics model learns from: the commands as the driver "
        "sent them (cut to max_step from the last one and to the servo limits) or as the "
        "policy wanted them, so that the driver's limits are part of the arm the model "
        "learns, as the policy search predicts with the policy's outputs; cut: as sent, and "
        "the predictions cut the policy's outputs to max_step as the driver does "
        "(learner/trajectory.py, StepLimit)",
    )
    tower_penalty: Literal["centres", "rim", "solid"] = Field(
        "solid",
        description="the shape of the tower's penalties (server/cost_field.py): centres, one "
        "Gaussian per tower block on its centre (RSS 2011 Sec. V-C), which prices a held "
        "block touching the top block no higher than the placement; rim, the top block's "
        "replaced by Gaussians around its axis where the held block's centre is when it or a "
        "finger touches the top block from the side (setup 2's training collisions 54% -> "
        "16%); solid (the default), the rim and flat Gaussians that fill the top block's "
        "inside, which a move from beside the tower to its top can cut through in one step "
        "(16% -> 1%, docs/reproduction.md)",
    )
    tower_penalties: bool | None = Field(
        None,
        description="headless runs (run, sweep): the tower's Gaussian penalties in the cost "
        "(RSS 2011 Sec. IV-D) in either setup; null: the paper's protocol, setup 2 only",
    )


class TrackerSettings(_Settings):
    """Click-seeded colour tracking of the block (server/robot/tracker.py)."""

    hue_tolerance: int = Field(
        6,
        description="seed region growing: hue difference from the "
        "clicked pixel (OpenCV hue, 0-180)",
    )
    saturation_tolerance: int = Field(70, description="... and saturation difference (0-255)")
    value_tolerance: int = Field(110, description="... and brightness difference (0-255)")
    min_value: float = Field(
        40.0,
        description="darkest brightness (0-255) still matched: "
        "the hue of near-black pixels is noise",
    )
    hue_margin: float = Field(
        4.0, description="tracking: hue margin around the seed region's 2nd-98th percentile hues"
    )
    search: float = Field(3.0, description="search window half-size in block sizes")
    min_pixels: int = Field(12, description="fewest matching pixels that are still the block")
    min_depth_pixels: int = Field(8, description="fewest valid depth pixels on the block")
    max_size: float = Field(
        3.0, description="a region larger than this many block faces is background, not the block"
    )
    min_visible: float = Field(
        0.4,
        description="a region smaller than this fraction of a block face is a hidden block: lost",
    )
    max_speed: float = Field(
        1.0, description="fastest plausible block motion (m/s); a bigger jump counts as lost"
    )
    surface_offset: float = Field(
        0.65,
        description="block centre behind the visible surface's "
        "centroid along the viewing ray, in half "
        "edges (a cube seen from ~20 deg above)",
    )
