"""The 3-D view (viser, in the service's process): table, tower, target, the arm, the camera
frustum; p(x_0) and the predicted p(x_t) of a trial as 95% ellipsoids; the observed
trajectories of all trials (the latest highlighted, older faded); the cost function as a
coloured slice at the target's height (the paper's Fig. 5b) and optionally as a 3-D cloud.
The GUI picks the session and the trial and toggles the layers; a thread redraws when trials
come in.

States live in the camera frame (x right, y down, z forward); the view draws in the arm's
frame (z up): ``p_world = R p_cam + c`` with the camera pose of the session's settings, and
covariances ``R S R^T``.
"""

from __future__ import annotations

import threading

import numpy as np
from sqlmodel import Session, select

from .db import PredictionRow, SessionRow, TrialRow
from .session_camera import camera_of

CHI2_3_95 = 7.814727903251178  # 95% quantile of chi^2 with 3 degrees of freedom
TABLE = ((0.2, 0.0, -0.01), (1.2, 1.0, 0.02))  # centre, dimensions (al5d.xml)


def _unit_sphere(subdivisions: int = 2) -> tuple[np.ndarray, np.ndarray]:
    t = (1 + 5**0.5) / 2
    v = [
        (-1, t, 0),
        (1, t, 0),
        (-1, -t, 0),
        (1, -t, 0),
        (0, -1, t),
        (0, 1, t),
        (0, -1, -t),
        (0, 1, -t),
        (t, 0, -1),
        (t, 0, 1),
        (-t, 0, -1),
        (-t, 0, 1),
    ]
    f = [
        (0, 11, 5),
        (0, 5, 1),
        (0, 1, 7),
        (0, 7, 10),
        (0, 10, 11),
        (1, 5, 9),
        (5, 11, 4),
        (11, 10, 2),
        (10, 7, 6),
        (7, 1, 8),
        (3, 9, 4),
        (3, 4, 2),
        (3, 2, 6),
        (3, 6, 8),
        (3, 8, 9),
        (4, 9, 5),
        (2, 4, 11),
        (6, 2, 10),
        (8, 6, 7),
        (9, 8, 1),
    ]
    verts = [np.array(p, float) / np.linalg.norm(p) for p in v]

    def mid(cache, a, b):
        key = (min(a, b), max(a, b))
        if key not in cache:
            m = verts[a] + verts[b]
            verts.append(m / np.linalg.norm(m))
            cache[key] = len(verts) - 1
        return cache[key]

    for _ in range(subdivisions):
        cache, faces = {}, []
        for a, b, c in f:
            ab, bc, ca = mid(cache, a, b), mid(cache, b, c), mid(cache, c, a)
            faces += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        f = faces
    return np.array(verts), np.array(f, dtype=np.uint32)


SPHERE = _unit_sphere()


def ellipsoid(mean, cov) -> np.ndarray:
    """Vertices of the 95% ellipsoid of N(mean, cov) (on the unit icosphere's faces)."""
    w, V = np.linalg.eigh((np.asarray(cov) + np.asarray(cov).T) / 2)
    A = V * np.sqrt(np.maximum(w, 0.0) * CHI2_3_95)
    return SPHERE[0] @ A.T + mean


def cost_colours(c: np.ndarray) -> np.ndarray:
    """Cost in [0, 1 + obstacle weights] to RGB: blue (low) -> yellow -> red (high)."""
    t = np.clip(c / max(1.0, float(np.max(c))), 0, 1)[:, None]
    lo, mid, hi = np.array([40, 80, 220]), np.array([250, 220, 60]), np.array([220, 30, 30])
    return np.where(t < 0.5, lo + (mid - lo) * (2 * t), mid + (hi - mid) * (2 * t - 1)).astype(
        np.uint8
    )


#: The slice's colour scale: the saturating part of the cost, 0 (the target) .. 1 (far), from
#: dark blue through green to pale yellow (viridis' ends and middle), fading out towards 1 so
#: that the structure near the target shows and the saturated plateau is see-through; the
#: obstacle penalties (cost above 1) in red, more opaque the higher.
SCALE = np.array([[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]])


def cost_rgba(c: np.ndarray) -> np.ndarray:
    """RGBA (uint8) of cost values ``c`` (any shape) for the translucent slice."""
    t = np.clip(c, 0.0, 1.0)
    pos = t * (len(SCALE) - 1)
    i = np.minimum(pos.astype(int), len(SCALE) - 2)
    f = (pos - i)[..., None]
    rgb = SCALE[i] * (1 - f) + SCALE[i + 1] * f
    alpha = 0.85 * (1.0 - t) ** 0.7
    over = np.clip(c - 1.0, 0.0, 1.0)[..., None]  # the tower's penalty
    rgb = rgb * (1 - over) + np.array([215, 25, 28]) * over
    alpha = np.maximum(alpha, 0.75 * over[..., 0])
    return np.concatenate([rgb, 255 * alpha[..., None]], -1).astype(np.uint8)


def colour_bar(width: int = 256, height: int = 18) -> np.ndarray:
    """The slice's colour scale as an image (cost 0 .. 2, left to right), on white."""
    c = np.linspace(0, 2, width)[None, :].repeat(height, 0)
    rgba = cost_rgba(c).astype(float) / 255
    return (255 * (rgba[..., :3] * rgba[..., 3:] + (1 - rgba[..., 3:]))).astype(np.uint8)


class SceneView:
    def __init__(self, engine, host: str, port: int):
        import viser

        self.engine = engine
        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        self.server.scene.set_up_direction("+z")
        # Plain lights: no shadows (a 95% ellipsoid's shadow on the table means nothing) and no
        # image-based lighting. Without a GPU (software WebGL, as in the browser tests) the two
        # made every frame cost most of a core: the dashboard's first 20 s took 21 CPU-s with
        # them and 7-9 without (docs/benchmarks.md).
        self.server.scene.configure_default_lights(True, cast_shadow=False)
        self.server.scene.configure_environment_map(None)
        self.server.scene.add_light_hemisphere("/light", intensity=1.5)
        # the workspace in frame (table, arm, tower, target), from beside the real camera; also
        # where "reset view" goes
        self.server.initial_camera.position = (0.44, -0.36, 0.3)
        self.server.initial_camera.look_at = (0.11, 0.0, 0.09)
        # a small panel docked beside the scene, not over it (and it minimises to a strip)
        self.server.gui.configure_theme(control_width="small", show_share_button=False)
        self.server.gui.main_panel.dock_right()
        self.server.gui.main_panel.set_width(240)
        gui = self.server.gui
        self.session = gui.add_dropdown("session", ["-"], initial_value="-")
        self.trial = gui.add_dropdown("trial", ["latest"], initial_value="latest")
        self.layers = {
            name: gui.add_checkbox(name, on)
            for name, on in (
                ("predictions", True),
                ("trajectories", True),
                ("cost slice", True),
                ("cost cloud", False),
                ("arm", True),
                ("camera", True),
            )
        }
        self.status = gui.add_markdown("no session yet")
        with gui.add_folder("cost slice", expand_by_default=False):
            gui.add_markdown(
                "At the target's height. Colour: the cost c(x) from 0 at the target (dark) to "
                "1 far away (see-through); red: the tower's penalties (above 1)."
            )
            gui.add_image(colour_bar(), label="cost 0 .. 1 .. 2")
        gui.add_markdown(
            "Ellipsoids: 95% of the predicted p(x_t); **red**: the steps the forecast found "
            "risky (collision probability above 1%)."
        )
        for handle in (self.session, self.trial, *self.layers.values()):
            handle.on_update(self._on_gui)
        self._signature = None
        self._replay: tuple[int, int, int] | None = None  # session, trial, step (dashboard)
        self._detected: tuple[int, list] = (-1, [])  # a session's detected, unstored blocks
        self._detected_handles: list = []
        self.replay_marks: dict = {}  # the replayed step's handles (observed, predicted)
        self._predictions: list = []
        self._lock = threading.RLock()
        self._updating = False  # the view itself is setting GUI values
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._poll, daemon=True, name="viser-scene")
        self._thread.start()

    def replay(self, session_id: int, trial: int, step: int) -> None:
        """Show one step of a trial: the session and trial are chosen, the observed block and
        the predicted 95% ellipsoid of that step are marked (the dashboard's replay)."""
        with self._lock:
            self._replay = (session_id, trial, step)
            self._updating = True
            try:
                if str(session_id) in self.session.options:
                    self.session.value = str(session_id)
            finally:
                self._updating = False
        self.redraw(force=True)

    def show_detected(self, session_id: int, centres: list) -> None:
        """Draw the tower blocks the dashboard found in the depth image (camera frame), before
        the operator accepts them (nothing is stored)."""
        with self._lock:
            self._detected = (session_id, [list(map(float, c)) for c in centres])
        self.redraw(force=True)

    def close(self) -> None:
        self._stop.set()
        self.server.stop()

    def _on_gui(self, _event) -> None:
        if not self._updating:
            self.redraw(force=True)

    # -- polling -----------------------------------------------------------------------------
    def _poll(self) -> None:
        while not self._stop.wait(1.0):
            try:
                self.redraw()
            except Exception as e:  # the view must never take the service down
                self.status.content = f"view error: {type(e).__name__}: {e}"

    def _sessions(self, db) -> list[str]:
        return [str(i) for i in db.exec(select(SessionRow.id).order_by(SessionRow.id)).all()]

    def redraw(self, force: bool = False) -> None:
        with self._lock, Session(self.engine) as db:
            ids = self._sessions(db)
            if not ids:
                return
            self._updating = True
            try:
                if tuple(self.session.options) != tuple(ids):
                    keep = self.session.value if self.session.value in ids else ids[-1]
                    self.session.options = ids
                    self.session.value = keep
                row = db.get(SessionRow, int(self.session.value))
                trials = db.exec(
                    select(TrialRow).where(TrialRow.session_id == row.id).order_by(TrialRow.index)
                ).all()
                options = ["latest"] + [str(t.index) for t in trials]
                if tuple(self.trial.options) != tuple(options):
                    keep = self.trial.value if self.trial.value in options else "latest"
                    self.trial.options = options
                    self.trial.value = keep
                replay = self._replay
                if replay is not None and replay[0] == row.id and str(replay[1]) in options:
                    self.trial.value = str(replay[1])
            finally:
                self._updating = False
            signature = (
                row.id,
                len(trials),
                row.target is not None,
                self.trial.value,
                self._replay,
                repr(self._detected),
            )
            if signature == self._signature and not force:
                return
            self._signature = signature
            preds = {
                p.trial_index: p
                for p in db.exec(select(PredictionRow).where(PredictionRow.session_id == row.id))
            }
            self._draw(row, trials, preds)

    # -- drawing -----------------------------------------------------------------------------
    def _draw(self, row, trials, preds) -> None:
        from .robot.config import RigSettings
        from .robot.tasks import Task

        settings = RigSettings.from_snapshot(row.config.get("sim", {}))
        pose = camera_of(row.config)  # the survey's, where the session made one
        R, c = pose.rotation, pose.centre
        task = Task(row.block, row.setup)
        show = {k: v.value for k, v in self.layers.items()}
        chosen = (
            trials[-1]
            if trials and self.trial.value == "latest"
            else next((t for t in trials if str(t.index) == self.trial.value), None)
        )
        self._draw_rig(settings, task, R, c, show, chosen)
        text = [f"**session {row.id}**: B{row.block}, setup {row.setup}, {len(trials)} trials"]
        if row.target is None:
            self.status.content = "\n\n".join(text + ["capture the start state and target"])
            return
        edge = settings.block.edge
        target, m0 = (np.asarray(p, float) @ R.T + c for p in (row.target, row.start_state))
        sc = self.server.scene
        sc.add_icosphere("/target", edge / 4, (30, 170, 60), position=target)
        S0 = (edge / 4) ** 2 * np.eye(3)
        sc.add_mesh_simple(
            "/x0", ellipsoid(m0, R @ S0 @ R.T), SPHERE[1], color=(60, 160, 255), opacity=0.35
        )
        self._draw_trials(trials, chosen, R, c, show)
        pred = preds.get(chosen.index) if chosen is not None else None
        told = (chosen.forecast or {}) if chosen is not None else {}
        self._draw_prediction(pred, R, c, show, set(told.get("risky_steps") or []))
        if pred is not None:
            text.append(
                f"prediction of trial {chosen.index}: {len(pred.means)} steps, "
                f"J = {sum(pred.costs):.2f}"
            )
        self._draw_cost(row, edge, target, R, c, show)
        self._draw_replay(row, chosen, pred, R, c)
        self._draw_detected(row, edge, R, c)
        if chosen is not None:
            known = chosen.distance_cm is not None  # the real arm knows no true distance
            text.append(
                f"trial {chosen.index} ({chosen.kind}): "
                + (f"{chosen.distance_cm:.2f} cm from the target at T" if known else "tracked")
            )
        self.status.content = "\n\n".join(text)

    def _draw_rig(self, settings, task, R, c, show, chosen) -> None:
        """The table, the tower, the camera and the arm at the chosen trial's last command."""
        from viser import transforms as tf

        from .robot import kinematics

        sc, cam, edge = self.server.scene, settings.camera.model_dump(), settings.block.edge
        sc.add_box("/table", (200, 185, 160), TABLE[1], position=TABLE[0])
        for j, centre in enumerate(task.obstacles(settings)):
            sc.add_box(f"/tower/B{j + 1}", (40, 90, 215), (edge,) * 3, position=centre)
        sc.add_camera_frustum(
            "/camera",
            fov=2 * np.arctan(cam["height"] / 2 / cam["focal"]),
            aspect=cam["width"] / cam["height"],
            scale=0.08,
            wxyz=tf.SO3.from_matrix(R).wxyz,
            position=c,
            visible=show["camera"],
        )
        pulses = (
            np.asarray(chosen.controls[-1])
            if chosen is not None and chosen.controls
            else task.start_pulses(settings)
        )
        pts = kinematics.chain(kinematics.pulses_to_degrees(pulses, settings.servo), settings.arm)
        sc.add_line_segments(
            "/arm/links",
            np.stack([pts[:-1], pts[1:]], 1),
            (120, 120, 130),
            thickness=0.012,
            visible=show["arm"],
        )
        for k, p in enumerate(pts[:-1]):  # base, shoulder, elbow, wrist
            sc.add_icosphere(f"/arm/joint{k}", 0.012, (60, 60, 70), position=p, visible=show["arm"])
        sc.add_box(  # the held block in the gripper
            "/arm/block", (230, 120, 30), (edge,) * 3, position=pts[-1], visible=show["arm"]
        )

    def _draw_trials(self, trials, chosen, R, c, show) -> None:
        """Every observed trajectory, the chosen one highlighted."""
        for t in trials:
            states = np.array([s if s[0] is not None else [np.nan] * 3 for s in t.states], float)
            w = states[np.all(np.isfinite(states), 1)] @ R.T + c
            hot = chosen is not None and t.index == chosen.index
            if len(w) >= 2:
                self.server.scene.add_line_segments(
                    f"/trials/{t.index}",
                    np.stack([w[:-1], w[1:]], 1),
                    (255, 140, 0) if hot else (150, 150, 150),
                    thickness=0.004 if hot else 0.0015,
                    visible=show["trajectories"],
                )

    def _draw_prediction(self, pred, R, c, show, risky: set[int]) -> None:
        """The predicted p(x_t) of the chosen trial's policy, as 95% ellipsoids; the steps the
        forecast found risky in red."""
        for handle in self._predictions:
            handle.remove()
        self._predictions = []
        if pred is None:
            return
        for k, (m, S) in enumerate(zip(pred.means, pred.covs)):
            shade = int(255 * (k + 1) / len(pred.means))
            self._predictions.append(
                self.server.scene.add_mesh_simple(
                    f"/prediction/{k}",
                    ellipsoid(np.asarray(m) @ R.T + c, R @ np.array(S) @ R.T),
                    SPHERE[1],
                    color=(220, 30, 30) if k + 1 in risky else (255, 255 - shade // 2, 60),
                    opacity=0.5 if k + 1 in risky else 0.3,
                    visible=show["predictions"],
                )
            )

    def _draw_detected(self, row, edge, R, c) -> None:
        """The detected blocks: orange wireframe cubes where the depth image put them."""
        for h in self._detected_handles:
            h.remove()
        sid, centres = self._detected
        self._detected_handles = [
            self.server.scene.add_box(
                f"/detected/{k}",
                (255, 150, 0),
                (edge,) * 3,
                wireframe=True,
                position=np.asarray(p, float) @ R.T + c,
            )
            for k, p in enumerate(centres if sid == row.id else [])
        ]

    def _draw_replay(self, row, chosen, pred, R, c) -> None:
        """The replayed step: the observed block (orange ball) and its predicted ellipsoid."""
        sc, replay = self.server.scene, self._replay
        on = replay is not None and chosen is not None and replay[:2] == (row.id, chosen.index)
        k = replay[2] if on and replay is not None else 0
        state = chosen.states[k] if on and chosen is not None and k < len(chosen.states) else None
        seen = state is not None and None not in state
        self.replay_marks = {}
        self.replay_marks["observed"] = sc.add_icosphere(
            "/replay/observed",
            0.008,
            (255, 110, 0),
            position=np.asarray(state, float) @ R.T + c if seen else (0.0, 0.0, 0.0),
            visible=bool(seen),
        )
        m, S = (
            (pred.means[k - 1], pred.covs[k - 1])
            if on and pred and 1 <= k <= len(pred.means)
            else (None, None)
        )
        self.replay_marks["predicted"] = sc.add_mesh_simple(
            "/replay/predicted",
            ellipsoid(np.asarray(m) @ R.T + c, R @ np.array(S) @ R.T)
            if m is not None
            else SPHERE[0],
            SPHERE[1],
            color=(30, 110, 255),
            opacity=0.55,
            visible=m is not None,
        )

    def _draw_cost(self, row, edge, target, R, c, show) -> None:
        """The cost function: a slice at the target's height, and optionally a cloud."""
        from .cost_field import cost_at
        from .robot.config import EpisodeSettings

        shape = EpisodeSettings.from_snapshot(
            row.config.get("episode", {}), strict=False
        ).tower_penalty

        def cost(points):
            return cost_at((points - c) @ R, row.target, edge, row.obstacles or [], shape)

        sc = self.server.scene
        half, n = 0.15, 121
        g = np.linspace(-half, half, n)
        X, Y = np.meshgrid(g, g[::-1])  # image rows from +y (top) to -y
        plane = np.stack([X + target[0], Y + target[1], np.full(X.shape, target[2])], -1)
        sc.add_image(
            "/cost/slice",
            cost_rgba(cost(plane.reshape(-1, 3)).reshape(n, n)),
            2 * half,
            2 * half,
            position=target,
            cast_shadow=False,
            receive_shadow=False,
            visible=show["cost slice"],
        )
        if show["cost cloud"]:
            g3 = np.linspace(-0.12, 0.12, 17)
            cloud = np.stack(np.meshgrid(g3, g3, g3 / 1.5), -1).reshape(-1, 3) + target
            v = cost(cloud)
            keep = v > 0.5
            sc.add_point_cloud("/cost/cloud", cloud[keep], cost_colours(v[keep]), point_size=0.006)
        else:
            sc.add_point_cloud("/cost/cloud", np.zeros((1, 3)), (0, 0, 0), visible=False)
