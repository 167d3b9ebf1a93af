"""Forward and inverse kinematics of the AL5D-like chain and the servo angle convention.

Joint zero (1.5 ms on every servo) is upper arm up, forearm level, wrist down. A joint angle is
``(pulse - centre) * 1000 / us_per_degree`` degrees. Positions are the held block's centre in
the arm's frame (x forward, z up, origin on the table under the base axis).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .config import ArmGeometry, ServoModel


def pulses_to_degrees(u: ArrayLike, servo: ServoModel) -> np.ndarray:
    return (np.asarray(u, float) - servo.centre) * 1000.0 / servo.us_per_degree


def degrees_to_pulses(q: ArrayLike, servo: ServoModel) -> np.ndarray:
    return servo.centre + np.asarray(q, float) * servo.us_per_degree / 1000.0


def tilt_map(servo: ServoModel) -> tuple[np.ndarray, float]:
    """(p, q): the held block's tilt in radians is ``p @ u + q`` for pulses u (ms). The hand's
    pitch is the sum of the shoulder, elbow and wrist angles (their axes are parallel), zero
    when the wrist points straight down."""
    per_ms = np.deg2rad(1000.0 / servo.us_per_degree)
    p = per_ms * np.array([0.0, 1.0, 1.0, 1.0])
    return p, -3.0 * per_ms * servo.centre


def level_map(servo: ServoModel) -> tuple[np.ndarray, np.ndarray]:
    """(E, e): the pulses ``u = E w + e`` of the base, shoulder and elbow pulses w, with the
    wrist's chosen so that the hand's pitch (``tilt_map``) is zero: the wrist follows the other
    two joints and keeps the held block level as the commands set it."""
    p, q = tilt_map(servo)
    E = np.vstack([np.eye(3), -p[:3] / p[3]])
    return E, np.array([0.0, 0.0, 0.0, -q / p[3]])


def position_map(
    u: ArrayLike, servo: ServoModel, arm: ArmGeometry
) -> tuple[np.ndarray, np.ndarray]:
    """(P, q): the block centre for pulses v, linearized at pulses u: ``p(v) ~ P @ v + q``
    (m, arm frame, v in ms), by central differences of ``forward``."""
    u = np.asarray(u, float)

    def at(v: np.ndarray) -> np.ndarray:
        return forward(pulses_to_degrees(v, servo), arm)

    step = 1e-4
    P = np.stack([(at(u + step * e) - at(u - step * e)) / (2 * step) for e in np.eye(len(u))], 1)
    return P, at(u) - P @ u


def height_map(u: ArrayLike, servo: ServoModel, arm: ArmGeometry) -> tuple[np.ndarray, float]:
    """(p, q): the block centre's height for pulses v, linearized at pulses u:
    ``h(v) ~ p @ v + q`` (the last row of ``position_map``). For the wrist-down poses within
    1 cm of the targets of B2-B6 it is off by at most 1.2 mm, within 3 cm by 5-19 mm (B6, the
    highest, the most)."""
    P, q = position_map(u, servo, arm)
    return P[2], float(q[2])


def forward(q_deg: ArrayLike, arm: ArmGeometry) -> np.ndarray:
    """Block centre (..., 3) for joint angles (..., 4) in degrees."""
    q = np.deg2rad(np.asarray(q_deg, float))
    a1 = q[..., 1]
    a2 = a1 + q[..., 2] + np.pi / 2
    a3 = a2 + q[..., 3] + np.pi / 2
    r = arm.upper_arm * np.sin(a1) + arm.forearm * np.sin(a2) + arm.wrist_to_block * np.sin(a3)
    z = (
        arm.base_height
        + arm.upper_arm * np.cos(a1)
        + arm.forearm * np.cos(a2)
        + arm.wrist_to_block * np.cos(a3)
    )
    return np.stack([r * np.cos(q[..., 0]), r * np.sin(q[..., 0]), z], -1)


def forward_sinusoids(
    servo: ServoModel, arm: ArmGeometry
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(o, B, Omega, phi): ``forward`` as a sum of sines of the pulses u (ms), exactly,
    ``p(u) = o + B sin(Omega u + phi)``. With each link's angle from the vertical a_i and the
    base's yaw q_0, all linear in u: ``x = sum_i L_i (sin(a_i + q_0) + sin(a_i - q_0)) / 2``,
    ``y = sum_i L_i (cos(a_i - q_0) - cos(a_i + q_0)) / 2``, ``z = h + sum_i L_i cos a_i``;
    five sines per link (a cosine is a sine a quarter turn on). B (3, 15), Omega (15, 4)."""
    k = np.deg2rad(1000.0 / servo.us_per_degree)  # radians per ms
    yaw = np.array([k, 0, 0, 0]), -k * servo.centre
    lengths = (arm.upper_arm, arm.forearm, arm.wrist_to_block)
    B, Omega, phi = [], [], []
    for i, length in enumerate(lengths):  # a_i = q_1 + ... + q_{i+1} + i pi / 2
        g = np.array([0.0, *(k * (j <= i) for j in range(3))])
        a = g, -k * servo.centre * (i + 1) + i * np.pi / 2
        half = length / 2
        for sign, shift, amp in (
            (1, 0.0, (half, 0.0, 0.0)),  # sin(a + q0)
            (-1, 0.0, (half, 0.0, 0.0)),  # sin(a - q0)
            (-1, np.pi / 2, (0.0, half, 0.0)),  # cos(a - q0)
            (1, np.pi / 2, (0.0, -half, 0.0)),  # cos(a + q0)
            (0, np.pi / 2, (0.0, 0.0, length)),  # cos a
        ):
            Omega.append(a[0] + sign * yaw[0])
            phi.append(a[1] + sign * yaw[1] + shift)
            B.append(amp)
    return np.array([0.0, 0.0, arm.base_height]), np.array(B).T, np.array(Omega), np.array(phi)


def inverse(p: ArrayLike, arm: ArmGeometry) -> np.ndarray:
    """Joint angles (degrees) that put the block centre at ``p`` with the wrist pointing
    straight down, elbow up. Raises ValueError when ``p`` is out of reach."""
    x, y, z = np.asarray(p, float)
    yaw = np.arctan2(y, x)
    r = np.hypot(x, y)
    dz = z + arm.wrist_to_block - arm.base_height  # the wrist axis above the shoulder axis
    d2 = r**2 + dz**2
    l1, l2 = arm.upper_arm, arm.forearm
    c = (d2 - l1**2 - l2**2) / (2 * l1 * l2)
    if not -1.0 <= c <= 1.0:
        raise ValueError(
            f"block position {np.round(np.asarray(p, float), 3).tolist()} is out of the arm's reach"
        )
    elbow = np.arccos(c)  # the angle between the upper arm and the forearm's extension
    # The upper arm's angle from the vertical, elbow up: the forearm bends down from it.
    phi = np.arctan2(r, dz)  # direction of the wrist from the vertical
    a1 = phi - np.arctan2(l2 * np.sin(elbow), l1 + l2 * np.cos(elbow))
    a2 = a1 + elbow
    q = np.array([yaw, a1, a2 - a1 - np.pi / 2, np.pi / 2 - a2])
    return np.rad2deg(q)


def chain(q_deg: ArrayLike, arm: ArmGeometry) -> np.ndarray:
    """Points of the chain (5, 3): base, shoulder, elbow, wrist, block centre (arm frame)."""
    q = np.deg2rad(np.asarray(q_deg, float))
    angles = np.cumsum([q[1], q[2] + np.pi / 2, q[3] + np.pi / 2])  # each link from vertical
    lengths = [arm.upper_arm, arm.forearm, arm.wrist_to_block]
    pts = [np.zeros(2), np.array([0.0, arm.base_height])]  # (r, z)
    for a, length in zip(angles, lengths):
        pts.append(pts[-1] + length * np.array([np.sin(a), np.cos(a)]))
    rz = np.array(pts)
    return np.stack([rz[:, 0] * np.cos(q[0]), rz[:, 0] * np.sin(q[0]), rz[:, 1]], -1)


def camera_pose(cam: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """(R, c): the OpenCV camera axes (columns) and centre in the arm's frame, the same
    look-at construction as the MJCF camera."""
    c = np.asarray(cam["position"], float)
    f = np.asarray(cam["look_at"], float) - c
    f /= np.linalg.norm(f)
    x = np.cross(f, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    up = np.cross(x, f)
    return np.stack([x, -up, f], 1), c
