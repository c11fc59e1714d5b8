"""The rig: the only place that knows the twin from the real robot.

On the real robot it is the driver the setup names.  In the twin it is also the world, the board
built into the robot model on a bracket mounted off its design, the true transforms to score
against, and the noise that makes the twin's observations look like the real rig's.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from calibration.target import DEFAULT_TARGET, T_TCP_TARGET_NOMINAL, CharucoTarget
from twin import transforms as tf
from twin.config import SetupConfig


@dataclass(frozen=True)
class ObservationNoise:
    """What the twin adds to its perfect observations to look like the real rig.

    The rendered corners already carry the renderer's pixel quantisation (up to 0.5 px per edge);
    on top of that: optical blur (Gaussian, ``blur_sigma`` px), sensor noise (Gaussian,
    ``image_sigma`` grey levels of 255), and encoder / kinematic error on the reported TCP pose
    (Gaussian, ``tcp_position_sigma`` m per axis and ``tcp_rotation_sigma_deg`` degrees per axis).
    """

    image_sigma: float = 2.0
    blur_sigma: float = 0.7
    tcp_position_sigma: float = 0.0002
    tcp_rotation_sigma_deg: float = 0.02

    def image(self, rgb: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """``rgb`` (H, W, 3) uint8, blurred and with sensor noise drawn from ``rng``."""
        out = rgb.astype(np.float32)
        if self.blur_sigma > 0:
            out = cv2.GaussianBlur(out, (0, 0), self.blur_sigma)
        if self.image_sigma > 0:
            out = out + rng.normal(0.0, self.image_sigma, out.shape).astype(np.float32)
        return np.clip(np.round(out), 0, 255).astype(np.uint8)

    def pose(self, T: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """``T`` (4x4, m) with encoder error drawn from ``rng``: turned about its own axes and
        shifted along the base axes."""
        dR = Rotation.from_rotvec(np.radians(rng.normal(0.0, self.tcp_rotation_sigma_deg, 3))).as_matrix()
        return tf.make(T[:3, :3] @ dR, T[:3, 3] + rng.normal(0.0, self.tcp_position_sigma, 3))

    def to_dict(self) -> dict:
        """The settings with their units, as the result file records them."""
        return {"image_sigma_grey_levels": self.image_sigma, "blur_sigma_px": self.blur_sigma,
                "tcp_position_sigma_m": self.tcp_position_sigma,
                "tcp_rotation_sigma_deg": self.tcp_rotation_sigma_deg}


@dataclass
class Rig:
    """A connected driver and, in the twin only, its world, the board on the gripper and the
    truth: ``T_base_camera_true`` (the camera's true mount) and ``T_tcp_target_true`` (the
    bracket as built), both 4x4, m."""

    driver: object
    world: object = None                        # twin only
    twin_target: object = None                  # twin only: calibration.target.TwinTarget
    T_base_camera_true: np.ndarray | None = None
    T_tcp_target_true: np.ndarray | None = None

    def close(self) -> None:
        """Disconnect the driver, then close the twin's world (if any)."""
        self.driver.disconnect()
        if self.world is not None:
            self.world.close()


def perturbed_mount(T: np.ndarray, rng: np.random.Generator, position: float, angle_deg: float) -> np.ndarray:
    """``T`` moved by ``position`` m and turned by ``angle_deg`` about random directions."""
    d = rng.normal(size=3)
    w = rng.normal(size=3)
    dR = Rotation.from_rotvec(np.radians(angle_deg) * w / np.linalg.norm(w)).as_matrix()
    return tf.make(T[:3, :3] @ dR, T[:3, 3] + position * d / np.linalg.norm(d))


def open_rig(setup: SetupConfig, rng: np.random.Generator, target: CharucoTarget = DEFAULT_TARGET,
             mount_error: tuple[float, float] = (0.003, 1.5)) -> Rig:
    """Connect the driver the setup names (``twin.drivers.create_driver``).  In the twin, build
    the world on ``rng`` and fix the board to the gripper, mounted ``mount_error`` (m, degrees)
    off the design as a real bracket would be, so the solver has to find the mount too.

    Returns:
        the connected rig; ``Rig.close`` disconnects it.
    """
    from twin.drivers import create_driver, driver_class

    if not driver_class(setup.driver.type).is_twin:
        driver = create_driver(setup)
        driver.connect()
        return Rig(driver)
    from calibration.target import attach_to_gripper
    from twin.sim.world import World

    # One generator for the mount, the camera's depth noise (drawn from world.rng) and whatever
    # the caller draws next, so a seed fixes the whole run.
    world = World(setup.robot, setup.scene, rng=rng)
    driver = create_driver(setup, world=world)
    driver.connect()
    mount = perturbed_mount(T_TCP_TARGET_NOMINAL, rng, *mount_error)
    tt = attach_to_gripper(world, target, mount, arm=setup.driver.arm)
    return Rig(driver, world, tt, setup.true_extrinsics().matrix, mount)
