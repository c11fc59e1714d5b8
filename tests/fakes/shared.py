"""Expensive twin objects shared by the test modules of the real-robot drivers (one per process).

Each URDF load costs 1.5-4 s on a loaded machine; tests that change a shared object's state put
it back (``World.save``/``restore`` or joint resets)."""
from __future__ import annotations

import functools

from twin import transforms as tf
from twin.config import RobotConfig, SetupConfig
from twin.paths import CONFIGS_DIR

REAL_CONFIG = CONFIGS_DIR / "real.yaml"


@functools.lru_cache(maxsize=None)
def robot_config() -> RobotConfig:
    return RobotConfig.from_yaml()


@functools.lru_cache(maxsize=None)
def real_setup() -> SetupConfig:
    return SetupConfig.from_yaml(REAL_CONFIG)


@functools.lru_cache(maxsize=None)
def kinematics() -> dict:
    """``{side: twin.ik.Kinematics}`` for both arms."""
    from twin.ik import Kinematics

    robot = robot_config()
    return {side: Kinematics(robot, side) for side in robot.arms}


def fake_fk(side: str, angles: dict):
    """Endpoint pose of the fake Baxter from the twin's forward kinematics: (xyz, quat_xyzw)."""
    kin = kinematics()[side]
    T = kin.fk([angles[j] for j in kin.arm.joints])
    return tf.to_pos_quat(T)


@functools.lru_cache(maxsize=None)
def preview_world():
    """A twin world (no objects) for previews and mirroring; restore what you change."""
    from twin.sim.world import World

    setup = real_setup()
    return World(setup.robot, setup.scene)
