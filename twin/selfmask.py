"""The robot's own silhouette in a camera image, rendered from the twin's robot model.

A :class:`RobotMask` renders Baxter alone (no table, no objects) at measured joint positions,
seen from a frame's ``T_base_camera`` with the frame's intrinsics, into a boolean mask: True
where the robot is.  It needs only the robot description, the joints, the extrinsics and the
intrinsics, so it serves the real robot as well as the twin.

The robot is the kinematic copy that :class:`twin.ik.Kinematics` keeps in a DIRECT client of its
own, loaded at the identity: the URDF's ``base`` link is the base frame, as in
``twin.sim.world.World`` (which puts the same link at ``T_world_base``).  Rendering is PyBullet's
TinyRenderer, of which only the segmentation is used, optionally at a reduced resolution and
upsampled; links wholly outside the view are hidden first (the renderer's cost is in their
triangles).  The mask is then dilated so that the silhouette's edge pixels (mixed robot and
background) are masked too.
"""
from __future__ import annotations

import math

import cv2
import numpy as np
import pybullet as pb

from twin import bullet
from twin import transforms as tf
from twin.config import Intrinsics, RobotConfig
from twin.hulls import link_hulls
from twin.ik import Kinematics, KinematicsError

__all__ = ["RobotMask", "link_visual_bounds", "render_intrinsics"]


# Optical frame (z forward, y down) -> OpenGL eye frame (z backward, y up).
_T_OPTICAL_GL = np.diag([1.0, -1.0, -1.0, 1.0])


def render_intrinsics(intr: Intrinsics, scale: float) -> Intrinsics:
    """The intrinsics of the same camera rendered at ``scale`` times the resolution.

    Pixel ``i`` of the small image covers pixels ``i / scale ... (i + 1) / scale`` of the full one
    (OpenCV's pixel-centre convention: ``u_small + 0.5 = scale * (u + 0.5)``), so nearest-neighbour
    upsampling puts every small pixel back over the full pixels it was rendered for.

    Raises:
        ValueError: ``scale`` not in (0, 1] or the image would be empty.
    """
    if not 0 < scale <= 1:
        raise ValueError(f"render scale must be in (0, 1], got {scale}")
    w, h = int(round(intr.width * scale)), int(round(intr.height * scale))
    if w < 1 or h < 1:
        raise ValueError(f"render scale {scale} leaves no pixels of a {intr.width} x {intr.height} image")
    sx, sy = w / intr.width, h / intr.height
    return Intrinsics(width=w, height=h, fx=intr.fx * sx, fy=intr.fy * sy, cx=sx * (intr.cx + 0.5) - 0.5,
                      cy=sy * (intr.cy + 0.5) - 0.5, depth_min=intr.depth_min, depth_max=intr.depth_max)


def _tiny_projection(intr: Intrinsics, near: float, far: float) -> list:
    """OpenGL projection matrix (column-major, 16) of the pinhole ``intr`` for PyBullet's
    TinyRenderer, which samples each pixel at its corner: the matrix of
    ``twin.sim.camera.projection_matrix(intr, near, far, raster_offset=(0, 0))``, which the twin's
    camera renders with (tests/test_selfmask.py checks that they agree)."""
    W, H = intr.width, intr.height
    P = np.zeros((4, 4))
    P[0, 0] = 2 * intr.fx / W
    P[0, 2] = 1 - 2 * intr.cx / W
    P[1, 1] = 2 * intr.fy / H
    P[1, 2] = (2 * intr.cy + 2) / H - 1
    P[2, 2] = -(far + near) / (far - near)
    P[2, 3] = -2 * far * near / (far - near)
    P[3, 2] = -1.0
    return P.T.reshape(-1).tolist()


def _view(T_base_camera: np.ndarray) -> list:
    """OpenGL view matrix (column-major, 16) of an optical-frame camera pose in the base frame."""
    return tf.inv(T_base_camera @ _T_OPTICAL_GL).T.reshape(-1).tolist()


#: Each URDF's links' visual bounding boxes (``_measure_visual_bounds``), by URDF file: measured
#: once per process, they depend on the meshes only.
_VISUAL_BOUNDS: dict[str, dict[int, np.ndarray]] = {}
#: Their links' names by index, by URDF file (``link_visual_bounds(by_name=True)``).
_LINK_NAMES: dict[str, dict[int, str]] = {}
#: Growth of each measured visual bounding box, m: covers the measuring views' pixel size (~1 cm)
#: and thin parts narrower than a pixel.
BOUNDS_MARGIN = 0.03


def _link_pose(c, body: int, link: int) -> np.ndarray:
    """``T_base_link`` (4x4, m) of a link's URDF frame (-1: the base link)."""
    if link == -1:
        return tf.from_pos_quat(*c.getBasePositionAndOrientation(body))
    s = c.getLinkState(body, link, computeForwardKinematics=True)
    return tf.from_pos_quat(s[4], s[5])


def _measure_visual_bounds(c, body: int, links: list[int], reach: float = 1.2, distance: float = 4.0,
                           pixels: int = 256) -> dict[int, np.ndarray]:
    """The corners (8, 3) of each link's visual bounding box in its own frame, m.

    Collision shapes do not bound Baxter's visuals (its upper elbow's mesh is drawn by one link
    and collides as another's cylinder), and PyBullet gives no visual mesh vertices; so each link
    is rendered alone from six distant cameras along its frame's axes and the box holds every
    surface point they see (an extreme point along an axis faces the camera on that axis), grown
    by ``BOUNDS_MARGIN``.  Links nothing of which is seen within ``reach`` (m) of their origin are
    left out: they are always drawn.  Leaves every link drawn (opaque white) and the joints as found.
    """
    intr = Intrinsics(width=pixels, height=pixels, fx=pixels / 2 * distance / reach, fy=pixels / 2 * distance / reach,
                      cx=(pixels - 1) / 2, cy=(pixels - 1) / 2, depth_min=distance - 1.5 * reach,
                      depth_max=distance + 1.5 * reach)
    near, far = intr.depth_min, intr.depth_max
    proj = _tiny_projection(intr, near, far)
    v, u = np.mgrid[0:pixels, 0:pixels]
    rays = np.stack([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, np.ones(u.shape)], axis=-1)
    for link in links:
        c.changeVisualShape(body, link, rgbaColor=[1.0, 1.0, 1.0, 0.0])
    bounds = {}
    for link in links:
        c.changeVisualShape(body, link, rgbaColor=[1.0, 1.0, 1.0, 1.0])
        T_base_link = _link_pose(c, body, link)
        seen = []
        for axis in range(3):
            for sign in (1.0, -1.0):
                forward = -sign * np.eye(3)[axis]             # the camera looks back at the origin
                side = np.eye(3)[(axis + 1) % 3]
                R_link_camera = np.stack([side, np.cross(forward, side), forward], axis=1)
                T_link_camera = tf.make(R_link_camera, -distance * forward)
                _, _, _, zbuf, seg = c.getCameraImage(
                    pixels, pixels, viewMatrix=_view(T_base_link @ T_link_camera), projectionMatrix=proj,
                    renderer=pb.ER_TINY_RENDERER, shadow=0)
                hit = np.asarray(seg).reshape(pixels, pixels) == body
                z = far * near / (far - (far - near) * np.asarray(zbuf, dtype=float).reshape(pixels, pixels))
                if hit.any():
                    seen.append(tf.apply(T_link_camera, rays[hit] * z[hit][:, None]))
        if seen:
            p = np.concatenate(seen)
            lo, hi = p.min(axis=0) - BOUNDS_MARGIN, p.max(axis=0) + BOUNDS_MARGIN
            bounds[link] = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                                     for z in (lo[2], hi[2])])
        c.changeVisualShape(body, link, rgbaColor=[1.0, 1.0, 1.0, 0.0])
    for link in links:
        c.changeVisualShape(body, link, rgbaColor=[1.0, 1.0, 1.0, 1.0])
    return bounds


def link_visual_bounds(robot: RobotConfig, by_name: bool = False) -> dict:
    """Each link's visual bounding box (8, 3 corners, m, in its own frame; ``_measure_visual_bounds``)
    of ``robot``'s URDF, by link index (``by_name``: by link name, the base link ``"base"``):
    measured once per process (on a kinematic copy of its own, or the first ``RobotMask``'s),
    shared with every ``RobotMask``."""
    key = str(robot.urdf_file())
    if key not in _VISUAL_BOUNDS or key not in _LINK_NAMES:
        kin = Kinematics(robot, visuals=True)
        try:
            _measured(key, kin)
        finally:
            kin.close()
    bounds = _VISUAL_BOUNDS[key]
    if not by_name:
        return bounds
    return {_LINK_NAMES[key][i]: corners for i, corners in bounds.items()}


def _measured(key: str, kin: Kinematics) -> dict[int, np.ndarray]:
    """The visual bounds and link names of the URDF ``key`` loaded in ``kin`` (its robot alone),
    measured there unless they already were."""
    c, body = kin.client, kin.body
    if key not in _VISUAL_BOUNDS:
        _VISUAL_BOUNDS[key] = _measure_visual_bounds(c, body, sorted({v[1] for v in c.getVisualShapeData(body)}))
    if key not in _LINK_NAMES:
        _LINK_NAMES[key] = {-1: c.getBodyInfo(body)[0].decode(), **{i: n for n, i in kin.link_index.items()}}
    return _VISUAL_BOUNDS[key]


class RobotMask:
    """Renders where the robot is in a camera image.

    Args:
        robot: the robot description (its URDF and meshes).
        dilate_px: grow the mask by this many pixels (of the full image) in every direction, so
            that the silhouette's edge does not survive; 0 keeps the rendered silhouette.
        scale: render at this fraction of the image's resolution (0 < scale <= 1) and upsample;
            the upsampled silhouette is within about ``1 / scale`` pixels of the full-resolution
            one, which ``dilate_px`` should cover.
        near_clip: robot parts nearer to the lens than this (m) are not drawn; None: the
            camera's minimum depth (``Intrinsics.depth_min``), as the twin's camera renders.  At
            the design mount Baxter's right upper shoulder sits 2-4 cm in front of the lens: a
            smaller ``near_clip`` masks it (a third of the image), although no depth is measured
            there.

    Raises:
        ValueError: ``dilate_px`` negative or ``scale`` outside (0, 1], ``near_clip`` not positive.
    """

    def __init__(self, robot: RobotConfig, dilate_px: int = 2, scale: float = 0.5,
                 near_clip: float | None = None):
        if dilate_px < 0 or int(dilate_px) != dilate_px:
            raise ValueError(f"dilate_px must be a whole number of pixels >= 0, got {dilate_px}")
        if not 0 < scale <= 1:
            raise ValueError(f"render scale must be in (0, 1], got {scale}")
        if near_clip is not None and not near_clip > 0:
            raise ValueError(f"near_clip must be positive (m), got {near_clip}")
        self.robot = robot
        self.near_clip = near_clip
        self.dilate_px = int(dilate_px)
        self.scale = float(scale)
        self._kinematics = Kinematics(robot, visuals=True)     # the robot alone, base link at the identity
        c, body = self._kinematics.client, self._kinematics.body
        self._movable = {n: j for n, j in self._kinematics.joint_index.items()
                         if c.getJointInfo(body, j)[2] != pb.JOINT_FIXED}
        self._kernel = (None if self.dilate_px == 0 else
                        cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * self.dilate_px + 1,) * 2))
        self._links = sorted({v[1] for v in c.getVisualShapeData(body)})   # links with a visual shape
        key = str(robot.urdf_file())
        self._bounds = _measured(key, self._kinematics)
        shapes: dict[int, list] = {}
        for v in c.getVisualShapeData(body):
            if v[1] != -1:      # the base's pose here is its inertia's, not the frame its shapes are in
                shapes.setdefault(v[1], []).append(v)
        self._hulls = link_hulls(key, shapes)
        # the links on no movable joint (the pedestal, the torso): still in the camera's view
        # wherever the camera is fixed to the base
        parent = {j: c.getJointInfo(body, j)[16] for j in range(c.getNumJoints(body))}
        moved = {j for j in parent if c.getJointInfo(body, j)[2] != pb.JOINT_FIXED}

        def fixed(link: int) -> bool:
            while link != -1:
                if link in moved:
                    return False
                link = parent[link]
            return True

        self._fixed = frozenset(l for l in self._links if fixed(l))
        self._fixed_drawn: dict[tuple, bool] = {}     # (camera, render, links) -> they drew a pixel
        self._shown = dict.fromkeys(self._links, True)

    @bullet.errors_as(KinematicsError)
    def set_joints(self, joints: dict[str, float]) -> None:
        """Put the model at ``joints`` (name -> rad or m); every movable joint not named goes to 0.

        Joints the URDF has but keeps fixed (Baxter reports ``head_nod`` and ``torso_t0``) are
        ignored.

        Raises:
            ValueError: a name the URDF does not have, or a position that is not finite.
            RuntimeError: the mask was closed.
            twin.ik.KinematicsError: its PyBullet client failed.
        """
        kin = self._kinematics
        if kin.client is None:
            raise RuntimeError("RobotMask is closed")
        unknown = sorted(n for n in joints if n not in kin.joint_index)
        if unknown:
            raise ValueError(f"joints {unknown} are not in the URDF {self.robot.urdf_file()}")
        bad = {n: q for n, q in joints.items() if not math.isfinite(float(q))}
        if bad:
            raise ValueError(f"joint positions must be finite, got {bad}")
        for name, j in self._movable.items():
            kin.client.resetJointState(kin.body, j, float(joints.get(name, 0.0)))

    @bullet.errors_as(KinematicsError)
    def render(self, joints: dict[str, float], T_base_camera: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
        """The robot's pixels in the image of a camera at ``T_base_camera``.

        Args:
            joints: measured joint positions, name -> rad (m for the gripper fingers), both
                arms, head and fingers as measured; movable joints not named are at 0.
            T_base_camera: (4, 4) optical frame (x right, y down, z forward) -> base frame, m.
            intrinsics: the image's intrinsics.

        Returns:
            (H, W) bool, True = robot (dilated by ``dilate_px``), H, W those of ``intrinsics``.

        Raises:
            ValueError: as :meth:`set_joints`; ``T_base_camera`` not a finite (4, 4) transform.
            twin.ik.KinematicsError: its PyBullet client failed.
        """
        T = np.asarray(T_base_camera, dtype=float)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise ValueError(f"T_base_camera must be a finite (4, 4) transform, got shape {T.shape}")
        self.set_joints(joints)
        small = render_intrinsics(intrinsics, self.scale)
        near, far = self.near(intrinsics), intrinsics.depth_max
        shown = self._cull(T, small, near, far)
        # Links fixed to the base alone left in view draw the same pixels whatever the joints:
        # rendered once per camera pose, and not again where they drew none.
        key = (T.tobytes(), small, near, far, shown) if shown <= self._fixed else None
        if key is not None and self._fixed_drawn.get(key) is False:
            return np.zeros((intrinsics.height, intrinsics.width), dtype=bool)
        c = self._kinematics.client
        _, _, _, _, seg = c.getCameraImage(
            small.width, small.height, viewMatrix=_view(T), projectionMatrix=_tiny_projection(small, near, far),
            renderer=pb.ER_TINY_RENDERER, shadow=0)
        mask = (np.asarray(seg).reshape(small.height, small.width) == self._kinematics.body).astype(np.uint8)
        if key is not None:
            if len(self._fixed_drawn) >= 8:                    # a few camera poses kept
                self._fixed_drawn.pop(next(iter(self._fixed_drawn)))
            self._fixed_drawn[key] = bool(mask.any())
        if (small.width, small.height) != (intrinsics.width, intrinsics.height):
            mask = cv2.resize(mask, (intrinsics.width, intrinsics.height), interpolation=cv2.INTER_NEAREST)
        if self._kernel is not None:
            mask = cv2.dilate(mask, self._kernel)
        return mask.astype(bool)

    def near(self, intrinsics: Intrinsics) -> float:
        """Near clipping distance of the render, m: ``near_clip``, default the camera's minimum depth."""
        return intrinsics.depth_min if self.near_clip is None else self.near_clip

    def _cull(self, T_base_camera: np.ndarray, intr: Intrinsics, near: float, far: float) -> frozenset[int]:
        """Hide the links that lie wholly outside the view (TinyRenderer skips fully transparent
        shapes): the pedestal, the parked arm and the head cost most of a render's time, and a
        link right in front of the lens (nearer than ``near``) costs the most per triangle.
        Returns the links left shown.

        A link is hidden when its visual bounding box (``_measure_visual_bounds``) or its convex
        hull (``twin.hulls.link_hulls``: tighter, where the box's margin reaches into the view)
        lies outside one plane of the view frustum: conservative, it never hides a link that
        reaches into the view."""
        kin = self._kinematics
        c, body = kin.client, kin.body
        T_camera_base = tf.inv(T_base_camera)
        # Image edges as slopes x / z and y / z of the rays through the outer pixel borders.
        x_lo, x_hi = (-0.5 - intr.cx) / intr.fx, (intr.width - 0.5 - intr.cx) / intr.fx
        y_lo, y_hi = (-0.5 - intr.cy) / intr.fy, (intr.height - 0.5 - intr.cy) / intr.fy

        def outside(p: np.ndarray) -> bool:
            x, y, z = p[:, 0], p[:, 1], p[:, 2]
            return bool(np.all(z < near) or np.all(z > far) or np.all(x < x_lo * z) or np.all(x > x_hi * z)
                        or np.all(y < y_lo * z) or np.all(y > y_hi * z))

        for link in self._links:
            T = T_camera_base @ _link_pose(c, body, link)
            show = not ((link in self._bounds and outside(tf.apply(T, self._bounds[link])))
                        or (link in self._hulls and outside(tf.apply(T, self._hulls[link]))))
            if show != self._shown[link]:
                c.changeVisualShape(body, link, rgbaColor=[1.0, 1.0, 1.0, 1.0 if show else 0.0])
                self._shown[link] = show
        return frozenset(l for l, s in self._shown.items() if s)

    def close(self) -> None:
        """Disconnect the mask's physics client (idempotent)."""
        self._kinematics.close()

    def __enter__(self) -> "RobotMask":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _measure(n: int = 20) -> None:
    """Print the cost of one mask at the twin's camera, design mount, per render scale."""
    import time

    from twin.config import SetupConfig

    setup = SetupConfig.from_yaml()
    intr, _ = setup.intrinsics()
    T_base_camera = setup.extrinsics().matrix
    arm = setup.robot.arm()
    joints = dict(zip(arm.joints, arm.neutral))
    for scale in (1.0, 0.5, 0.25):
        with RobotMask(setup.robot, scale=scale) as m:
            m.render(joints, T_base_camera, intr)
            t0 = time.perf_counter()
            for _ in range(n):
                mask = m.render(joints, T_base_camera, intr)
            ms = 1e3 * (time.perf_counter() - t0) / n
        print(f"{intr.width} x {intr.height}, scale {scale}: {ms:.1f} ms per mask ({mask.mean():.1%} robot)")


if __name__ == "__main__":
    _measure()
