"""The MuJoCo world: the AL5D-like arm with hobby servos, the held foam block, the tower,
the table and the camera's capture schedule, advanced on a simulated clock.

The servo model (per joint, updated every ``SERVO_DT``): the controller board interpolates the
pulse width linearly over a command's duration (as the SSC-32 does with ``T``); the servo's
motor follows with a speed limit and a deadband; each move lands with an error, twice as large
on shoulder and elbow: a repeatable part, a smooth function of the commanded angle fixed for
the servo set (``RepeatableError``), plus a random part drawn at every command (jerk); the
output shaft lags the motor by half the gear play in the direction of the last motion
(backlash); a soft position loop (``stiffness``, ``damping``)
lets gravity and random torque pulses swing the plastic arm, mostly vertically.

Ground truth the learner never sees: the block's true centre, contacts of the arm or the held
block with the tower, and whether a released block came to rest on the tower.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from importlib import resources
from string import Template

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from .. import kinematics
from ..config import RigSettings

SERVO_DT = 0.01  # s between servo-model updates
SWAY_DT = 0.1  # s between random torque pulses
COLLISION_GAP = 0.25  # s without contact that separate two collisions
FINGER_GAP = 0.005  # m between the fingers' ends and the held block's bottom face
FACE_TOLERANCE = 0.003  # m: a contact this close to a face is on that face
DISPLACED_M, DISPLACED_DEG = 0.003, 3.0  # a tower block moved more than this was displaced
#: Contact bits of the tower's geoms: solid (the arm, the table and each other), or, from a
#: reset until the tower is first rebuilt, ghost (the table and each other only): the rest
#: pose's held block overlaps a tower of three or more, and must not scatter it.
TOWER_SOLID, TOWER_GHOST = (3, 3), (4, 6)
JOINTS = ("base_yaw", "shoulder", "elbow", "wrist")
JERK_GAIN = np.array([0.5, 2.0, 2.0, 1.0])  # per joint, times ServoModel.jerk
SWAY_GAIN = np.array([0.3, 1.0, 1.0, 0.3])  # per joint, times ServoModel.sway


def _look_at(pos: ArrayLike, target: ArrayLike) -> str:
    """MuJoCo ``xyaxes`` of a camera at ``pos`` looking at ``target`` (z up in the image)."""
    f = np.asarray(target, float) - np.asarray(pos, float)
    f /= np.linalg.norm(f)
    x = np.cross(f, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(x, f)
    return " ".join(f"{v:.6f}" for v in (*x, *y))


def _fmt(v: ArrayLike) -> str:
    return " ".join(f"{float(a):.6g}" for a in np.atleast_1d(v))


def tower_top(settings: RigSettings, n_blocks: int) -> float:
    return n_blocks * settings.block.edge


def build_xml(settings: RigSettings, n_tower: int) -> str:
    """The MJCF of the world with ``n_tower`` blocks in the tower (B1..Bn)."""
    a, b, cam = settings.arm, settings.block, settings.camera
    e = b.edge / 2
    tx, ty = settings.tower.position
    tower = "\n".join(
        f'    <body name="tower{j + 1}" pos="{_fmt((tx, ty, (j + 0.5) * b.edge))}">'
        f'<freejoint name="tower{j + 1}"/><geom name="tower{j + 1}" class="foam" type="box"'
        f' size="{_fmt((e, e, e))}" mass="{b.mass:.6g}" contype="3" conaffinity="3"'
        f' rgba="{_fmt(settings.tower.rgba)}"/></body>'
        for j in range(n_tower)
    )
    hand = 0.025
    grip = a.wrist_to_block
    finger_top, finger_bottom = grip - e, grip + e - FINGER_GAP  # along the hand, downwards
    block_pos = (a.forearm, 0.0, a.base_height + a.upper_arm - grip)  # held, at joint zero
    fovy = float(np.rad2deg(2 * np.arctan(cam.height / 2 / cam.focal)))
    text = resources.files(__package__).joinpath("al5d.xml").read_text()
    return Template(text).substitute(
        timestep=settings.timestep,
        width=cam.width,
        height=cam.height,
        fovy=f"{fovy:.6f}",
        tower=tower,
        cam_pos=_fmt(cam.position),
        cam_xyaxes=_look_at(cam.position, cam.look_at),
        half_base=a.base_height / 2,
        base=a.base_height,
        upper=a.upper_arm,
        fore=a.forearm,
        hand_mid=hand,
        hand_half=hand,
        finger_y=e + 0.004,
        grip=grip,
        finger_mid=(finger_top + finger_bottom) / 2,
        finger_half=(finger_bottom - finger_top) / 2,
        block_pos=_fmt(block_pos),
        half_edge=e,
        block_mass=b.mass,
        block_rgba=_fmt(b.rgba),
        kp=settings.servo.stiffness,
        kv=settings.servo.damping,
    )


class RepeatableError:
    """Per servo, a fixed smooth function of the commanded angle with std ``std`` over angles:
    a sum of ``K`` sinusoids of periods around ``period`` with random phases, drawn once from
    the servo set's ``unit`` (the same arm in every session), not from the world's seed."""

    K = 4

    def __init__(self, std: float, period: float, unit: int):
        rng = np.random.default_rng([unit, 20111])
        self.std = std
        self.freq = 2 * np.pi / (period * rng.uniform(0.7, 1.4, (4, self.K)))
        self.phase = rng.uniform(0, 2 * np.pi, (4, self.K))

    def __call__(self, degrees: np.ndarray) -> np.ndarray:
        if not self.std:
            return np.zeros(4)
        waves = np.sin(self.freq * np.asarray(degrees)[:, None] + self.phase)
        return np.asarray(self.std * np.sqrt(2.0 / self.K) * waves.sum(1) * JERK_GAIN)


@dataclass
class ServoState:
    """The four servos: board interpolation, motor, output (degrees)."""

    board_from: np.ndarray
    board_to: np.ndarray
    t_start: float = 0.0
    duration: float = 1e-9
    motor: np.ndarray = field(default_factory=lambda: np.zeros(4))
    error: np.ndarray = field(default_factory=lambda: np.zeros(4))  # this move's landing error
    direction: np.ndarray = field(default_factory=lambda: np.ones(4))  # last motor motion sign

    def board(self, t: float) -> np.ndarray:
        s = np.clip((t - self.t_start) / self.duration, 0.0, 1.0)
        return self.board_from + (self.board_to - self.board_from) * s


@dataclass
class Capture:
    """A camera exposure: when it was taken, when it is delivered, the world state then."""

    index: int
    time: float
    delivered: float
    qpos: np.ndarray
    block: np.ndarray  # the block's true centre then (world frame)


class SimWorld:
    """The whole simulated setup for one task: a tower of ``n_tower`` blocks."""

    def __init__(self, settings: RigSettings | None = None, n_tower: int = 1, seed: int = 0):
        self.settings = settings or RigSettings()
        self.n_tower = n_tower
        self.model = mujoco.MjModel.from_xml_string(build_xml(self.settings, n_tower))
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._qadr = np.array([m.jnt_qposadr[m.joint(j).id] for j in JOINTS])
        self._dofadr = np.array([m.jnt_dofadr[m.joint(j).id] for j in JOINTS])
        self._block_q = m.jnt_qposadr[m.joint("block").id]
        self._block_v = m.jnt_dofadr[m.joint("block").id]
        self._hold = m.equality("hold").id
        self._block_body = m.body("block").id
        self._block_geom = m.geom("block").id
        self._wrist_body = m.body("wrist").id
        self._fingers = [m.geom(n).id for n in ("finger_l", "finger_r")]
        self._finger_contact = (
            m.geom_contype[self._fingers].copy(),
            m.geom_conaffinity[self._fingers].copy(),
        )
        self._cam = m.camera("kinect").id
        self._tower_geoms = [m.geom(f"tower{j + 1}").id for j in range(n_tower)]  # B1 first
        self._tower_q = [m.jnt_qposadr[m.joint(f"tower{j + 1}").id] for j in range(n_tower)]
        self._tower_v = [m.jnt_dofadr[m.joint(f"tower{j + 1}").id] for j in range(n_tower)]
        self._tower_home = self.data.qpos.copy()  # qpos0: the tower as built
        arm_bodies = {m.body(n).id for n in ("turret", "upper", "fore", "wrist")}
        self._arm_geoms = {g for g in range(m.ngeom) if m.geom_bodyid[g] in arm_bodies}
        mujoco.mj_forward(m, self.data)
        self._rel = self._relative_block_pose()
        sv = self.settings.servo
        self.repeatable = RepeatableError(sv.repeatable, sv.repeatable_period, sv.unit)
        self.reset(seed)

    # -- state ---------------------------------------------------------------------------------
    def reset(self, seed: int) -> None:
        """Arm at rest (1.5 ms everywhere), block in the gripper, clock at zero."""
        self.rng = np.random.default_rng(seed)
        mujoco.mj_resetData(self.model, self.data)
        zero = np.zeros(4)
        self.servo = ServoState(zero.copy(), zero.copy(), motor=zero.copy())
        self.data.ctrl[:] = 0.0
        self._steps = 0
        self._next_sway = 0.0
        self._sway = np.zeros(4)
        self.collisions: list[float] = []  # onsets of arm/held-block contacts with the tower
        self._last_touch = -np.inf
        self.captures: list[Capture] = []
        self._next_capture = 0
        self.grip()
        self.rebuild_tower(solid=False)
        self._schedule_capture()

    @property
    def time(self) -> float:
        return float(self.data.time)

    @property
    def held(self) -> bool:
        return bool(self.data.eq_active[self._hold])

    def joint_degrees(self) -> np.ndarray:
        return np.rad2deg(self.data.qpos[self._qadr])

    def block_centre(self) -> np.ndarray:
        """The block's true centre in the arm's (world) frame."""
        return self.data.xpos[self._block_body].copy()

    def block_tilt(self) -> float:
        """Degrees between the block's nearest face normal and the vertical (0: level)."""
        up = self.data.xmat[self._block_body].reshape(3, 3)[2]  # world z in the block's axes
        return float(np.rad2deg(np.arccos(min(1.0, float(np.max(np.abs(up)))))))

    def block_velocity(self) -> np.ndarray:
        return self.data.qvel[self._block_v : self._block_v + 6].copy()

    # -- servos --------------------------------------------------------------------------------
    def command(self, pulses: ArrayLike, duration: float) -> None:
        """A group move: every servo to ``pulses`` (ms) over ``duration`` (s)."""
        sv = self.settings.servo
        target = kinematics.pulses_to_degrees(pulses, sv)
        now = self.time
        self.servo.board_from = self.servo.board(now)
        self.servo.board_to = target
        self.servo.t_start, self.servo.duration = now, max(duration, 1e-6)
        self.servo.error = self.repeatable(target) + self.rng.normal(0.0, sv.jerk, 4) * JERK_GAIN

    def hold(self) -> np.ndarray:
        """Stop every servo where its motor is now; returns that pose in pulse widths."""
        here = self.servo.motor.copy()
        self.servo.board_from = self.servo.board_to = here
        self.servo.error = np.zeros(4)
        return kinematics.degrees_to_pulses(here, self.settings.servo)

    def _update_servos(self, dt: float) -> None:
        sv, s = self.settings.servo, self.servo
        goal = s.board(self.time) + s.error
        gap = goal - s.motor
        move = np.where(
            np.abs(gap) > sv.deadband / 2, np.clip(gap, -sv.speed * dt, sv.speed * dt), 0.0
        )
        s.direction = np.where(move != 0, np.sign(move), s.direction)
        s.motor = s.motor + move
        output = s.motor - s.direction * sv.backlash / 2
        self.data.ctrl[:] = np.deg2rad(output)

    # -- gripper -------------------------------------------------------------------------------
    def _relative_block_pose(self) -> tuple[np.ndarray, np.ndarray]:
        d = self.data
        wq, bq = d.xquat[self._wrist_body], d.xquat[self._block_body]
        iw = np.zeros(4)
        mujoco.mju_negQuat(iw, wq)
        rel_q = np.zeros(4)
        mujoco.mju_mulQuat(rel_q, iw, bq)
        rel_p = d.xmat[self._wrist_body].reshape(3, 3).T @ (
            d.xpos[self._block_body] - d.xpos[self._wrist_body]
        )
        return rel_p, rel_q

    def grip(self) -> None:
        """Put the block into the gripper (the operator's hand in the real setup). Where the
        block's place in the gripper is inside the table (a trial that ended pressing the
        block down), the operator waits: the block goes in as soon as the arm has lifted the
        gripper clear (checked at every servo update)."""
        self._grip_pending = True
        self._try_grip()

    def _try_grip(self) -> None:
        mujoco.mj_kinematics(self.model, self.data)
        d, (rel_p, rel_q) = self.data, self._rel
        pos = d.xpos[self._wrist_body] + d.xmat[self._wrist_body].reshape(3, 3) @ rel_p
        quat = np.zeros(4)
        mujoco.mju_mulQuat(quat, d.xquat[self._wrist_body], rel_q)
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, quat)
        lowest = pos[2] - np.abs(rot.reshape(3, 3)[2]) @ np.full(3, self.settings.block.edge / 2)
        if lowest < -0.001:  # below the table's top
            return
        self._grip_pending = False
        d.qpos[self._block_q : self._block_q + 3] = pos
        d.qpos[self._block_q + 3 : self._block_q + 7] = quat
        d.qvel[self._block_v : self._block_v + 6] = 0.0
        d.eq_active[self._hold] = 1
        self.model.geom_contype[self._fingers], self.model.geom_conaffinity[self._fingers] = (
            self._finger_contact
        )

    def release(self) -> None:
        """Open the gripper: the block is let go, and the fingers spread wider than a block,
        so from now on they pass beside the tower's top block (they touch nothing)."""
        self._grip_pending = False
        self.data.eq_active[self._hold] = 0
        self.model.geom_contype[self._fingers] = self.model.geom_conaffinity[self._fingers] = 0

    # -- the tower -----------------------------------------------------------------------------
    def rebuild_tower(self, solid: bool = True) -> None:
        """Stack the tower as built, at rest (the operator, before every trial); ``solid``:
        the arm and the block touch it (``TOWER_GHOST`` until then)."""
        self._tower_contacts(solid)
        d = self.data
        for q, v in zip(self._tower_q, self._tower_v):
            d.qpos[q : q + 7] = self._tower_home[q : q + 7]
            d.qvel[v : v + 6] = 0.0
        mujoco.mj_forward(self.model, d)

    def _tower_contacts(self, solid: bool) -> None:
        bits = TOWER_SOLID if solid else TOWER_GHOST
        (
            self.model.geom_contype[self._tower_geoms],
            self.model.geom_conaffinity[self._tower_geoms],
        ) = bits

    def tower_displacement(self) -> tuple[float, float]:
        """(metres, degrees): how far the most moved tower block is from where it was built."""
        shift, angle = 0.0, 0.0
        for q in self._tower_q:
            home, now = self._tower_home[q : q + 7], self.data.qpos[q : q + 7]
            shift = max(shift, float(np.linalg.norm(now[:3] - home[:3])))
            dot = abs(float(np.dot(now[3:], home[3:]))) / float(np.linalg.norm(now[3:]))
            angle = max(angle, float(np.rad2deg(2 * np.arccos(min(1.0, dot)))))
        return shift, angle

    def tower_displaced(self) -> bool:
        """A tower block moved more than 3 mm or turned more than 3 degrees."""
        shift, angle = self.tower_displacement()
        return shift > DISPLACED_M or angle > DISPLACED_DEG

    def _top_block(self) -> tuple[np.ndarray, np.ndarray]:
        """Centre and rotation of the tower's top block now."""
        g = self._tower_geoms[-1]
        return self.data.geom_xpos[g].copy(), self.data.geom_xmat[g].reshape(3, 3).copy()

    def place_block(self, position: ArrayLike) -> None:
        """Put the (released) block at ``position`` (world frame), upright and at rest (the
        tower is solid from now on)."""
        self._tower_contacts(True)
        self.release()
        d = self.data
        d.qpos[self._block_q : self._block_q + 3] = position
        d.qpos[self._block_q + 3 : self._block_q + 7] = (1.0, 0.0, 0.0, 0.0)
        d.qvel[self._block_v : self._block_v + 6] = 0.0
        mujoco.mj_forward(self.model, d)

    # -- time ----------------------------------------------------------------------------------
    def advance_to(self, t: float) -> None:
        """Run the physics (servos, sway, contacts, camera exposures) until time ``t``."""
        m, d, st = self.model, self.data, self.settings
        wall0, sim0 = time.monotonic(), self.time
        servo_every = max(1, int(round(SERVO_DT / st.timestep)))
        while self.time < t - 1e-9:
            if self._steps % servo_every == 0:
                self._update_servos(servo_every * st.timestep)
                if self._grip_pending:
                    self._try_grip()
            if self.time >= self._next_sway - 1e-9:
                self._sway = self.rng.normal(0.0, st.servo.sway, 4) * SWAY_GAIN
                self._next_sway += SWAY_DT
                d.qfrc_applied[self._dofadr] = self._sway
            mujoco.mj_step(m, d)
            self._steps += 1
            self._check_contacts()
            while self.time >= self._pending_capture - 1e-9:
                self._capture()
            if st.realtime and self._steps % servo_every == 0:
                time.sleep(max(0.0, (self.time - sim0) - (time.monotonic() - wall0)))

    def _check_contacts(self) -> None:
        """A collision, as the paper counts it: while the block is held (the movement), an arm
        link, a finger or the held block touching a tower block anywhere but the held block's
        bottom face on the top face of the top block (placing the block is not one). Counted as
        onsets: contact that stops for less than ``COLLISION_GAP`` is the same collision. What
        happens after the release shows in ``tower_displaced``."""
        d = self.data
        touching = False
        for i in range(d.ncon if self.held else 0):
            c = d.contact[i]
            g1, g2 = c.geom1, c.geom2
            if g1 in self._tower_geoms:
                g1, g2 = g2, g1
            if g2 not in self._tower_geoms:
                continue
            if g1 in self._arm_geoms or (
                g1 == self._block_geom and not self._is_placement(c.pos, g2)
            ):
                touching = True
                break
        if touching:
            if self.time - self._last_touch > COLLISION_GAP:
                self.collisions.append(self.time)
            self._last_touch = self.time

    def _is_placement(self, point: np.ndarray, tower_geom: int) -> bool:
        """The contact at ``point`` is on the held block's bottom face and on the top face of
        the top tower block."""
        if tower_geom != self._tower_geoms[-1]:
            return False
        e, d = self.settings.block.edge / 2, self.data
        b = self._block_geom
        in_block = (point - d.geom_xpos[b]) @ d.geom_xmat[b].reshape(3, 3)
        top, rot = self._top_block()
        in_top = (point - top) @ rot
        return bool(in_block[2] < -e + FACE_TOLERANCE and in_top[2] > e - FACE_TOLERANCE)

    # -- camera schedule -----------------------------------------------------------------------
    def _schedule_capture(self) -> None:
        cam = self.settings.camera
        k = self._next_capture
        self._pending_capture = max(self.time, k / cam.rate + self.rng.normal(0.0, cam.jitter))

    def _capture(self) -> None:
        cam = self.settings.camera
        delay = cam.delay + abs(self.rng.normal(0.0, cam.jitter))
        self.captures.append(
            Capture(
                self._next_capture,
                self.time,
                self.time + delay,
                self.data.qpos.copy(),
                self.block_centre(),
            )
        )
        del self.captures[:-8]  # a few frames in flight are all a camera holds
        self._next_capture += 1
        self._schedule_capture()

    def capture(self, index: int) -> Capture | None:
        return next((c for c in self.captures if c.index == index), None)

    def latest_capture(self) -> Capture | None:
        """The newest exposure delivered by now."""
        done = [c for c in self.captures if c.delivered <= self.time]
        return done[-1] if done else None

    # -- the camera frame ----------------------------------------------------------------------
    def camera_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """(R, c): camera centre c and the rotation R whose columns are the camera's x right,
        y down, z forward axes (OpenCV convention) in the world frame."""
        R = self.data.cam_xmat[self._cam].reshape(3, 3) @ np.diag([1.0, -1.0, -1.0])
        return R, self.data.cam_xpos[self._cam].copy()

    def to_camera(self, p_world: ArrayLike) -> np.ndarray:
        R, c = self.camera_pose()
        return (np.asarray(p_world, float) - c) @ R

    def to_world(self, p_cam: ArrayLike) -> np.ndarray:
        R, c = self.camera_pose()
        return np.asarray(p_cam, float) @ R.T + c

    # -- outcomes ------------------------------------------------------------------------------
    def deposit_success(self) -> bool:
        """The released block rests on the tower's top block (where that block is now):
        centred within half an edge, at the right height within 1 cm, and (nearly) still."""
        edge = self.settings.block.edge
        p = self.block_centre()
        top, _ = self._top_block()
        centred = np.hypot(p[0] - top[0], p[1] - top[1]) <= edge / 2
        on_top = abs(p[2] - (top[2] + edge)) <= 0.01
        still = np.linalg.norm(self.block_velocity()[:3]) < 0.02
        return bool(not self.held and centred and on_top and still)
