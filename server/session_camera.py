"""The camera pose a session sees the arm through, and whether it still needs a survey.

A session's config keeps the survey's report under ``camera_pose``
(``server/robot/survey.py``); without one the pose is what ``CameraSettings`` states."""

from __future__ import annotations

from .robot.config import EpisodeSettings, RigSettings
from .robot.survey import CameraPose


def camera_of(config: dict) -> CameraPose:
    """The session's survey pose where one was made, else its settings' camera's."""
    stored = config.get("camera_pose")
    if stored:
        return CameraPose.from_dict(stored)
    return CameraPose.of_settings(RigSettings.from_snapshot(config.get("sim", {})))


def needs_survey(config: dict, real: bool) -> bool:
    """The session's kinematic prior takes the camera's pose from a survey, and none is made:
    on the real arm always (its ``CameraSettings`` are typed by hand), in the simulation with
    ``episode.prior_camera = "survey"``."""
    episode = EpisodeSettings.from_snapshot(config.get("episode", {}), strict=False)
    wants = episode.kinematic_prior > 0 and (real or episode.prior_camera == "survey")
    return wants and not config.get("camera_pose")
