"""Robot pixels out of the frame (twin.perception.selfmask), grasps only on supported objects
(twin.perception.support), and the detector with both."""
import dataclasses

import numpy as np
import pytest

from twin import transforms as tf
from twin.camera import RGBDFrame, deproject
from twin.config import Workspace
from twin.grasp import GraspRectangle
from twin.perception.selfmask import NEUTRAL_GREY, remove_robot, table_plane_depth
from twin.perception.support import SupportFilter

TABLE_Z = -0.18
TABLE_RGB = (180, 150, 110)
ROBOT = (slice(100, 200), slice(400, 520))     # rows, cols of the "arm" in the synthetic frame
OBJECT = (slice(300, 330), slice(250, 290))    # a 3 cm high block


@pytest.fixture
def frame(setup_config) -> RGBDFrame:
    """The design camera over a bare table, a block standing on it and an arm 20 cm above it."""
    intr, _ = setup_config.intrinsics()
    T = setup_config.extrinsics().matrix
    depth = table_plane_depth(intr, T, TABLE_Z)
    rgb = np.empty((intr.height, intr.width, 3), np.uint8)
    rgb[:] = TABLE_RGB
    depth[OBJECT] = table_plane_depth(intr, T, TABLE_Z + 0.03)[OBJECT]
    rgb[OBJECT] = (200, 30, 30)
    depth[ROBOT] = table_plane_depth(intr, T, TABLE_Z + 0.20)[ROBOT]
    rgb[ROBOT] = (90, 20, 20)
    return RGBDFrame(rgb=rgb, depth=depth, intrinsics=intr, T_base_camera=T, timestamp=1.5)


def robot_mask(frame) -> np.ndarray:
    mask = np.zeros(frame.depth.shape, bool)
    mask[ROBOT] = True
    return mask


def heights(frame, rows, cols) -> np.ndarray:
    """Base-frame z (m) of the pixels' depth points."""
    uv = np.stack([cols, rows], axis=1).astype(float)
    return tf.apply(frame.T_base_camera, deproject(uv, frame.depth[rows, cols], frame.intrinsics))[:, 2]


def test_table_plane_depth_lies_on_the_plane(frame):
    rows, cols = np.nonzero(table_plane_depth(frame.intrinsics, frame.T_base_camera, TABLE_Z) > 0)
    plane = dataclasses.replace(frame, depth=table_plane_depth(frame.intrinsics, frame.T_base_camera, TABLE_Z))
    assert np.allclose(heights(plane, rows[::97], cols[::97]), TABLE_Z, atol=1e-5)
    # Looking up, no pixel meets a plane below the camera in front of it.
    up = frame.T_base_camera @ tf.make(tf.from_xyz_rpy((0, 0, 0), (np.pi, 0, 0))[:3, :3], [0, 0, 0])
    assert table_plane_depth(frame.intrinsics, up, TABLE_Z).max() == 0.0


def test_remove_robot_puts_the_table_where_the_robot_was(frame):
    mask = robot_mask(frame)
    out = remove_robot(frame, mask, TABLE_Z)
    rows, cols = np.nonzero(mask)
    assert np.allclose(heights(out, rows, cols), TABLE_Z, atol=1e-5)
    assert (out.rgb[mask] == TABLE_RGB).all()
    assert np.array_equal(out.rgb[~mask], frame.rgb[~mask]) and np.array_equal(out.depth[~mask], frame.depth[~mask])
    assert out.metadata["robot_mask"] is not mask and np.array_equal(out.metadata["robot_mask"], mask)
    assert out.timestamp == frame.timestamp and out.intrinsics == frame.intrinsics
    # The caller's frame is untouched.
    assert (frame.rgb[ROBOT] == (90, 20, 20)).all()


def test_remove_robot_falls_back_to_grey_without_a_visible_table(frame):
    no_table = dataclasses.replace(frame, depth=np.zeros_like(frame.depth))
    out = remove_robot(no_table, robot_mask(frame), TABLE_Z)
    assert (out.rgb[robot_mask(frame)] == NEUTRAL_GREY).all()
    with pytest.raises(ValueError, match="does not fit"):
        remove_robot(frame, np.zeros((10, 10), bool), TABLE_Z)


def at(rows: slice, cols: slice) -> GraspRectangle:
    return GraspRectangle.from_params((cols.start + cols.stop) / 2, (rows.start + rows.stop) / 2, 0.0, 30.0, 15.0)


def test_support_filter(frame):
    masked = remove_robot(frame, robot_mask(frame), TABLE_Z)
    f = SupportFilter(TABLE_Z, Workspace((0.4, -0.5, TABLE_Z), (1.0, 0.2, 0.5)))
    assert f.reject(masked, at(*ROBOT)) == "on the robot"
    assert f.reject(masked, at(*OBJECT)) is None
    assert f.reject(masked, at(slice(380, 390), slice(100, 110))) == "not above the table: height 0.0 mm"
    # Without the mask, the arm 20 cm up is still refused by a lower ceiling ...
    assert f.reject(frame, at(*ROBOT)) is None
    assert SupportFilter(TABLE_Z, max_height=0.15).reject(frame, at(*ROBOT)) == "not above the table: height 200.0 mm"
    # ... and the block outside a workspace that does not hold it.
    assert SupportFilter(TABLE_Z, Workspace((0.9, -0.5, TABLE_Z), (1.0, 0.2, 0.5))).reject(
        masked, at(*OBJECT)) == "outside the workspace"
    holed = dataclasses.replace(masked, depth=np.where(np.isnan(masked.depth), 0, masked.depth))
    holed.depth[OBJECT] = np.nan
    assert f.reject(holed, at(*OBJECT)) == "no valid depth"
    with pytest.raises(ValueError, match="min_height"):
        SupportFilter(TABLE_Z, min_height=0.3)


def test_the_pixel_mask_is_where_objects_can_be(frame):
    """In the network's input (here the whole frame at half size): the block, not the table,
    not the robot (marked in the metadata), not outside the workspace; grown a few pixels."""
    T_net_image = np.array([[0.5, 0.0, 0.0], [0.0, 0.5, 0.0], [0.0, 0.0, 1.0]])
    shape = (frame.depth.shape[0] // 2, frame.depth.shape[1] // 2)
    marked = dataclasses.replace(frame, metadata={"robot_mask": robot_mask(frame)})
    f = SupportFilter(TABLE_Z, Workspace((0.4, -0.5, TABLE_Z), (1.0, 0.2, 0.5)))
    m = f.pixel_mask(marked, T_net_image, shape, grow=0)
    block = np.zeros(shape, bool)
    block[150:165, 125:145] = True
    assert m[block].mean() > 0.9 and m.sum() <= 1.1 * block.sum()
    assert not m[50:100, 200:260].any()                       # the arm
    # Unmarked, the arm 20 cm up stands within max_height: there too; below a lower ceiling not.
    assert f.pixel_mask(frame, T_net_image, shape, grow=0)[50:100, 200:260].mean() > 0.9
    assert not SupportFilter(TABLE_Z, max_height=0.15).pixel_mask(frame, T_net_image, shape, grow=0)[50:100, 200:260].any()
    grown = f.pixel_mask(marked, T_net_image, shape, grow=3)
    assert grown[m].all() and grown.sum() > m.sum()
    assert not SupportFilter(TABLE_Z, Workspace((0.9, -0.5, TABLE_Z), (1.0, 0.2, 0.5))).pixel_mask(
        marked, T_net_image, shape)[block].any()


@pytest.fixture(scope="module")
def arm_over_the_table(setup_config):
    """A twin frame with the right gripper 10 cm above the table inside the workspace crop, a
    lego brick beside it; the robot's mask; the detector as the trial builds it."""
    from twin.ik import Kinematics
    from twin.objects import load_object_set
    from twin.perception.crop import workspace_crop
    from twin.perception.detector import GraspDetector
    from twin.perception.preprocess import CropBox
    from twin.selfmask import RobotMask
    from twin.sim.camera import SimCamera
    from twin.sim.world import World
    from twin.trial import DEFAULT_MODEL

    intr, noise = setup_config.intrinsics()
    T = setup_config.extrinsics().matrix
    s, arm = setup_config.scene, setup_config.robot.arm()
    kin = Kinematics(setup_config.robot)
    with World(setup_config.robot, s) as w, RobotMask(setup_config.robot) as robot_mask:
        table_z = w.table_top_z
        brick = w.add_object(load_object_set("set1").get("lego_brick"), (0.72, -0.14), 0.3)
        w.settle()
        r = kin.ik(tf.make(np.diag([1.0, -1.0, -1.0]), (0.62, -0.28, table_z + 0.10)))
        w.reset_joints(arm.joints, r.q)
        w.reset_joints(arm.gripper.joints, [0.01, -0.01])
        joints = dict(zip(w.movable_joints, w.joint_states(w.movable_joints)[0]))
        frame = SimCamera(w.client, intr, w.T_world_base, T, noise, rng=np.random.default_rng(0)).render()
        mask = robot_mask.render(joints, T, intr)
        brick_pixels = frame.segmentation == brick.body
    kin.close()
    box = CropBox(*workspace_crop(intr, T, s.object_x_range, s.object_y_range, table_z))
    # Dense kernels: the sparse kernel's timing of each layer would take most of this test's time.
    detector = GraspDetector.from_checkpoint(DEFAULT_MODEL, box, bf16=False, sparse_kernel=False)
    workspace = Workspace((s.object_x_range[0], s.object_y_range[0], table_z),
                          (s.object_x_range[1], s.object_y_range[1], table_z + 0.3))
    return frame, mask, brick_pixels, table_z, detector, SupportFilter(table_z, workspace)


def on(mask: np.ndarray, g: GraspRectangle) -> bool:
    return bool(mask[int(round(g.center[1])), int(round(g.center[0]))])


def test_detector_finds_no_grasp_on_the_arm(arm_over_the_table):
    frame, mask, brick, table_z, detector, support = arm_over_the_table
    box = detector.box
    assert mask[box.y0:box.y0 + box.side, box.x0:box.x0 + box.side].mean() > 0.05, "the arm should be in the crop"
    raw = detector.detect(frame)
    assert any(on(mask, g) for g in raw.grasps), "the test needs a frame where the net proposes the arm"
    clean = remove_robot(frame, mask, table_z)
    det = detector.detect(clean, support=support)
    assert det.grasps and not any(on(mask, g) for g in det.grasps)
    assert all(on(brick, g) for g in det.grasps)
    assert len(det.grasps_net) == len(det.grasps) <= detector.top_n
    # The mask in the metadata alone is enough: the peaks are not even searched on the arm.
    marked = dataclasses.replace(frame, metadata={"robot_mask": mask})
    det = detector.detect(marked, support=support)
    assert det.grasps and not any(on(mask, g) for g in det.grasps)
    assert all(on(brick, g) for g in det.grasps)
    assert not any(r.endswith("on the robot") for r in det.rejected)


def test_detector_without_support_is_unchanged(arm_over_the_table):
    frame, _, _, _, detector, _ = arm_over_the_table
    a, b = detector.detect(frame), detector.detect(frame, support=None)
    assert [g.corners.tolist() for g in a.grasps] == [g.corners.tolist() for g in b.grasps]
    assert a.rejected == [] and len(a.grasps) <= detector.top_n


def test_the_object_crop_finds_the_object_not_the_arm(arm_over_the_table):
    from twin.perception.preprocess import object_crop

    frame, mask, brick, table_z, detector, _ = arm_over_the_table
    rows, cols = np.nonzero(brick)
    raw = object_crop(frame.depth, 160, detector.box)
    clean = object_crop(remove_robot(frame, mask, table_z).depth, 160, detector.box)
    assert raw.area > 5 * clean.area              # the arm is the largest blob of the raw frame
    x0, y0, x1, y1 = clean.bbox
    assert abs((x0 + x1) / 2 - cols.mean()) < 5 and abs((y0 + y1) / 2 - rows.mean()) < 5
