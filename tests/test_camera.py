"""The D435 model: pinhole-exact rendering, metric depth, deprojection and the noise model."""
import dataclasses

import numpy as np
import pybullet as pb
import pytest

from twin import transforms as tf
from twin.camera import DepthNoiseModel, deproject, project, robust_depth
from twin.sim.camera import SimCamera
from twin.config import DepthNoise
from twin.sim.world import World


@pytest.fixture(scope="module")
def scene(setup_config):
    with World(setup_config.robot) as w:
        intr, noise = setup_config.intrinsics()
        cam = SimCamera(w.client, intr, w.T_world_base, setup_config.extrinsics().matrix, noise,
                        rng=np.random.default_rng(0))
        yield w, cam


@pytest.mark.parametrize("p_base", [(0.68, -0.22, -0.10), (0.60, -0.32, -0.15), (0.80, -0.10, -0.05)])
def test_sphere_projects_within_1px_and_deprojects_within_2mm(scene, p_base):
    w, cam = scene
    r = 0.01
    vis = w.client.createVisualShape(pb.GEOM_SPHERE, radius=r, rgbaColor=[1, 0, 0, 1])
    col = w.client.createCollisionShape(pb.GEOM_SPHERE, radius=r)
    body = w.client.createMultiBody(0, col, vis, basePosition=tf.apply(w.T_world_base, p_base).tolist())
    try:
        f = cam.render(noise=False)
        T_camera_base = tf.inv(f.T_base_camera)
        p_cam = tf.apply(T_camera_base, np.array(p_base))
        uv_true = project(p_cam, f.intrinsics)
        vs, us = np.nonzero(f.segmentation == body)
        assert len(us) > 50
        uv = np.array([us.mean(), vs.mean()])
        assert np.linalg.norm(uv - uv_true) < 1.0, f"projected at {uv}, pinhole says {uv_true}"
        # Deproject the centre pixel's surface depth and step one radius along the ray.
        z = robust_depth(f.depth, *uv, radius=1)
        ray = deproject(uv, 1.0, f.intrinsics)
        ray /= np.linalg.norm(ray)
        surface = deproject(uv, z, f.intrinsics)
        centre = surface + r * ray
        assert np.linalg.norm(tf.apply(f.T_base_camera, centre) - p_base) < 0.002
    finally:
        w.client.removeBody(body)


def test_frame_contract(scene):
    w, cam = scene
    f = cam.render()
    i = f.intrinsics
    assert f.rgb.shape == (i.height, i.width, 3) and f.rgb.dtype == np.uint8
    assert f.depth.shape == (i.height, i.width) and f.depth.dtype == np.float32
    assert f.segmentation.shape == (i.height, i.width)
    valid = f.depth[f.depth > 0]
    # The table fills most of the view, 0.5-1.2 m away.
    assert 0.4 < np.median(valid) < 1.2
    assert (f.segmentation == w.table).mean() > 0.5


@pytest.mark.parametrize("z", [0.5, 1.0])
def test_noise_statistics_match_the_model(z):
    params = DepthNoise(enabled=True, edge_dropout=0.0, quantisation=0.0)
    model = DepthNoiseModel(params)
    depth = np.full((200, 200), z, np.float32)
    noisy = model.apply(depth, np.random.default_rng(5))
    err = noisy - depth
    expected = z ** 2 * 0.08 / (383.0 * 0.05)          # 1.04 mm at 0.5 m, 4.18 mm at 1 m
    assert model.rms(z) == pytest.approx(expected)
    assert abs(err.mean()) < 0.05 * expected
    assert err.std() == pytest.approx(expected, rel=0.03)


def test_noise_edges_quantisation_seed_and_switch():
    depth = np.full((100, 100), 0.8, np.float32)
    depth[:, 50:] = 0.7                                   # a 10 cm step: an edge at column 50
    model = DepthNoiseModel(DepthNoise(edge_dropout=1.0))
    a = model.apply(depth, np.random.default_rng(1))
    b = model.apply(depth, np.random.default_rng(1))
    assert np.array_equal(a, b)
    assert np.all(a[:, 49:51] == 0) and np.all(a[:, :48] > 0)
    assert np.allclose(a[a > 0] / 0.001, np.round(a[a > 0] / 0.001), atol=1e-3)
    off = DepthNoiseModel(dataclasses.replace(model.params, enabled=False)).apply(depth, np.random.default_rng(1))
    assert np.array_equal(off, depth)


def test_a_hull_out_of_view_draws_no_pixel(setup_config):
    """``hull_out_of_view`` against TinyRenderer: boxes placed around the camera, many across
    its plane (partly behind the lens), are drawn alone; every one the test calls out of view
    puts no pixel in the frame, and the test calls some of those across the plane out."""
    from scipy.spatial.transform import Rotation

    from twin import bullet
    from twin.sim.camera import hull_out_of_view, projection_matrix, view_matrix

    intr, _ = setup_config.intrinsics()
    c = bullet.connect(False)
    try:
        half = np.array([0.06, 0.03, 0.04])
        body = c.createMultiBody(0, -1, c.createVisualShape(pb.GEOM_BOX, halfExtents=half.tolist()))
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half
        rng = np.random.default_rng(4)
        out_across, drawn = 0, 0
        for _ in range(60):
            T = tf.make(Rotation.from_rotvec(rng.normal(0, 1.0, 3)).as_matrix(),
                        [rng.uniform(-0.5, 0.5), rng.uniform(-0.4, 0.4), rng.uniform(-0.1, 0.4)])
            pos, quat = tf.to_pos_quat(T)                 # the camera at the world's origin
            c.resetBasePositionAndOrientation(body, pos.tolist(), quat.tolist())
            seg = np.asarray(c.getCameraImage(intr.width, intr.height, viewMatrix=view_matrix(np.eye(4)),
                                              projectionMatrix=projection_matrix(intr), shadow=0,
                                              renderer=pb.ER_TINY_RENDERER)[4])
            pts = tf.apply(T, corners)
            if hull_out_of_view(pts, intr, 4.0):
                assert not np.any(seg == body), f"called out of view, yet drawn: box at {np.round(pos, 3)}"
                out_across += bool(pts[:, 2].min() < intr.depth_min < pts[:, 2].max())
            drawn += bool(np.any(seg == body))
        assert out_across >= 3 and drawn >= 5
    finally:
        c.disconnect()
