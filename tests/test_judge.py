"""The twin's judge (twin.sim.stage.TwinJudge): success from the object's true pose in the PyBullet
world, at least 10 cm above where it settled and touching both fingers, after the hold."""
import re

import numpy as np
import pytest

from twin.drivers import create_driver
from twin.ik import top_down_pose
from twin.objects import ObjectSpec
from twin.paths import OBJECTS_DIR
from twin.sim.stage import TwinJudge, TwinStage
from twin.trajectory import plan_joint_motion, plan_path

#: A 4 cm cube the gripper holds (tests/test_driver_sim.py).
BLOCK = ObjectSpec(name="block4", urdf=OBJECTS_DIR / "urdf" / "toy_cube.urdf", scale=4 / 3, mass=0.05,
                   friction=0.9)
LIFT = 0.15          # m, the lift: well above the judge's 10 cm
REASON = re.compile(r"^object (-?\d+\.\d) cm above rest, (between|not between) the fingers$")


@pytest.fixture(scope="module")
def rig(setup_config):
    """The trial's twin: a ``TwinStage`` (which places each attempt's object and makes its judge)
    and the simulated driver on its world."""
    stage = TwinStage(setup_config, seed=0)
    try:
        d = create_driver(setup_config, world=stage.world)
        with d:
            yield stage, d, setup_config.driver.arm
    finally:
        stage.close()


def rise_of(stage: TwinStage) -> float:
    """m, the block's height above where it settled, from the world."""
    w = stage.world
    return float(w.object_pose(BLOCK.name)[2, 3] - w.objects[BLOCK.name].rest_z)


def check_reason(reason: str, rise: float, between: bool) -> None:
    m = REASON.match(reason)
    assert m, reason
    assert float(m.group(1)) == pytest.approx(100 * rise, abs=0.051), reason
    assert m.group(2) == ("between" if between else "not between"), reason


def test_an_object_left_on_the_table_is_a_failure(rig):
    stage, d, arm = rig
    judge = stage.prepare(BLOCK, 0, 0)
    assert isinstance(judge, TwinJudge) and judge.min_lift == 0.10
    assert d.held_object(arm) is None
    ok, reason = judge.verify(d, arm)
    assert ok is False
    assert abs(rise_of(stage)) < 0.005
    check_reason(reason, rise_of(stage), between=False)
    assert reason == "object 0.0 cm above rest, not between the fingers"


def test_an_object_held_and_lifted_is_a_success(rig):
    """Gripped on the table it is no success yet (not lifted); lifted 15 cm and held, it is; a judge
    asking for more lift than that says no."""
    stage, d, arm = rig
    w = stage.world
    judge = stage.prepare(BLOCK, 0, 1)
    T = w.object_pose(BLOCK.name)
    p = T[:3, 3]
    yaw = (np.arctan2(T[1, 0], T[0, 0]) + np.pi / 4) % (np.pi / 2) - np.pi / 4    # square to the cube's faces
    A, kin = d.arm_config(arm), d.kinematics[arm]
    try:
        d.gripper_open(arm)
        pre = kin.ik(top_down_pose(p + [0, 0, LIFT], yaw))
        assert pre.success
        d.execute_trajectory(arm, plan_joint_motion(A, d.joint_positions(arm), pre.q))
        W, q = [pre.q], pre.q
        for dz in np.linspace(LIFT, 0.0, 16)[1:]:
            r = kin.ik(top_down_pose(p + [0, 0, dz], yaw), seed=q, rest=pre.q)
            assert r.success, dz
            q = r.q
            W.append(q)
        d.execute_trajectory(arm, plan_path(A, W))
        d.gripper_close(arm)
        assert d.held_object(arm) == BLOCK.name

        ok, reason = judge.verify(d, arm)               # gripped, still on the table
        assert ok is False
        check_reason(reason, rise_of(stage), between=True)
        assert rise_of(stage) < 0.01

        d.execute_trajectory(arm, plan_path(A, W[::-1]))
        w.step(int(round(0.5 / w.scene.time_step)))     # the hold
        ok, reason = judge.verify(d, arm)
        assert ok is True, reason
        assert rise_of(stage) == pytest.approx(LIFT, abs=0.02)
        check_reason(reason, rise_of(stage), between=True)

        ok, reason = TwinJudge(w, BLOCK.name, min_lift=LIFT + 0.05).verify(d, arm)
        assert ok is False
        check_reason(reason, rise_of(stage), between=True)
    finally:
        d.gripper_open(arm)
        w.settle()
        w.remove_objects()
        d.execute_trajectory(arm, plan_joint_motion(A, d.joint_positions(arm), A.neutral))


def test_an_object_lifted_but_not_between_the_fingers_is_a_failure(rig):
    """Raised 20 cm by hand (teleported), far from the open fingers: high enough, but not held."""
    stage, d, arm = rig
    w = stage.world
    judge = stage.prepare(BLOCK, 0, 2)
    body = w.objects[BLOCK.name].body
    pos, quat = w.client.getBasePositionAndOrientation(body)
    w.client.resetBasePositionAndOrientation(body, [pos[0], pos[1], pos[2] + 0.20], quat)
    assert rise_of(stage) == pytest.approx(0.20, abs=1e-6)
    assert d.held_object(arm) is None
    ok, reason = judge.verify(d, arm)
    assert ok is False
    check_reason(reason, rise_of(stage), between=False)
    assert reason == "object 20.0 cm above rest, not between the fingers"
