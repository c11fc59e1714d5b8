"""Baxter as it is (``twin.fidelity``): the profiles as a setup file writes them, the endpoint
wrench as Baxter publishes it, the guard that reads it, and the twin's driver with the model on:
free-space descents that never stop, coupled fingers, friction per material."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from twin.config import ConfigError, SetupConfig
from twin.fidelity import (PAD_FRICTION, ContactModel, Fidelity, FidelityError, ForceGuard, GripperModel,
                           GuardSettings, WrenchModel, WrenchNoise, WrenchSensor)
from twin.finger_clearance import FingerGeometry, touch_uncertainty, unreadable_push, unreadable_touch


# ---------------------------------------------------------------------- profiles
def test_profiles_by_name_and_with_overrides():
    assert Fidelity.from_setting("ideal") == Fidelity.ideal()
    assert Fidelity.from_setting(None) == Fidelity.baxter()
    f = Fidelity.from_setting({"profile": "baxter", "wrench": {"noise_force": 2.5}, "gripper": "off",
                               "camera_artefacts": False})
    assert f.wrench.noise_force == 2.5 and f.wrench.bias_force == WrenchModel().bias_force
    assert f.gripper is None and f.camera_artefacts is False and f.contact == ContactModel()
    g = Fidelity.from_setting({"profile": "ideal", "wrench": "on"})
    assert g.wrench == WrenchModel() and g.gripper is None


@pytest.mark.parametrize("value, match", [
    ("perfect", "profile must be one of"),
    ({"profile": "baxter", "wrenches": {}}, "unknown keys \\['wrenches'\\]"),
    ({"wrench": {"noise": 1.0}}, "wrench: unknown keys \\['noise'\\]"),
    ({"wrench": {"noise_force": -1.0}}, "wrench.noise_force must be a finite number >= 0, got -1.0"),
    ({"wrench": {"sign": "up"}}, "wrench.sign must be 'on_arm' or 'by_arm'"),
    ({"gripper": 3}, "gripper must be a mapping of figures, on or off"),
    ({"camera_artefacts": "yes"}, "camera_artefacts must be true or false"),
    ({"contact": {"scale": 0.0}}, "contact.scale must be in \\(0, 3\\]"),
    (5, "must be a profile name"),
])
def test_bad_fidelity_sections_say_what_is_wrong(value, match):
    with pytest.raises(FidelityError, match=match):
        Fidelity.from_setting(value, "setup.yaml: fidelity")


def test_a_setup_file_reads_its_fidelity_section(tmp_path):
    base = SetupConfig.from_yaml()
    assert base.fidelity == Fidelity.baxter()           # configs/sim.yaml: the default is Baxter as it is
    text = (base.source and open(base.source).read())
    p = tmp_path / "sim.yaml"
    root = SetupConfig.from_yaml.__globals__["paths"].CONFIGS_DIR
    p.write_text(text.replace("../", f"{root.parent}/").replace("profile: baxter", "profile: ideal"))
    assert SetupConfig.from_yaml(p).fidelity == Fidelity.ideal()
    p.write_text(text.replace("../", f"{root.parent}/").replace("profile: baxter", "profile: stiff"))
    with pytest.raises(ConfigError, match=f"{p}: fidelity: fidelity profile must be one of"):
        SetupConfig.from_yaml(p)


def test_the_ablation_switches_one_item_off():
    f = Fidelity.baxter().without("wrench")
    assert f.wrench is None and f.gripper is not None and f.profile == "baxter-wrench"
    assert Fidelity.baxter().without("camera_artefacts").camera_artefacts is False
    with pytest.raises(FidelityError, match="no fidelity item 'wrist'"):
        Fidelity.baxter().without("wrist")
    assert Fidelity.baxter().summary()["wrench"]["noise_force"] == WrenchModel().noise_force
    assert Fidelity.ideal().summary() == {"profile": "ideal", "wrench": None, "gripper": None, "contact": None,
                                          "arm": None, "camera_artefacts": False}


def test_pad_friction_is_the_coefficient_per_material():
    c = ContactModel()
    assert c.friction("wood") == PAD_FRICTION["wood"] == 0.7
    assert ContactModel(scale=0.6).friction("card") == pytest.approx(0.3)
    with pytest.raises(FidelityError, match="no pad friction for material 'glass'"):
        c.friction("glass")


def test_the_gripper_reports_its_position_in_whole_percent():
    g = GripperModel()
    assert g.quantise(0.5049) == pytest.approx(0.50) and g.quantise(0.506) == pytest.approx(0.51)
    assert GripperModel(position_step=0.0).quantise(0.5049) == 0.5049
    assert g.quantise(1.2) == 1.0


# ---------------------------------------------------------------------- the wrench as published
def _readings(model, n, true=np.zeros(6), q=np.zeros(7), seed=1):
    rng = np.random.default_rng(seed)
    s = WrenchSensor(model, rng)
    out, t = [], 0.0
    while len(out) < n:
        if s.update(t, true, q):
            out.append(s.latest)
        t += 0.005                                  # the twin's physics step
    return s, out


def test_readings_come_at_100_hz_one_cycle_late():
    s, out = _readings(WrenchModel(noise_force=0, noise_torque=0, drift_force=0, drift_torque=0), 5)
    stamps = [r.stamp for r in out]
    assert np.allclose(np.diff(stamps), 0.01)
    assert stamps[0] == 0.0                         # the first reading, published at t = 0.01 (one cycle late)


def test_the_noise_drift_and_bias_have_the_model_figures():
    m = WrenchModel()
    s, out = _readings(m, 2000)
    w = np.array([r.wrench for r in out])
    noise = WrenchNoise.of(w[-300:])                # standing still: bias constant, drift slow
    assert noise.force == pytest.approx(m.noise_force, rel=0.25)
    assert noise.torque == pytest.approx(m.noise_torque, rel=0.25)
    # the offset changes with the pose, several newtons over the joint range
    qs = np.random.default_rng(0).uniform(-1.5, 1.5, (400, 7))
    b = np.array([s.bias(q) for q in qs])
    assert b[:, :3].std() == pytest.approx(m.bias_force, rel=0.35)
    assert np.linalg.norm(s.bias(qs[0]) - s.bias(qs[0] + 1e-3)) < 0.05          # smooth in the pose
    # the payload term pulls down; the sign convention flips everything
    flat = WrenchModel(noise_force=0, noise_torque=0, drift_force=0, drift_torque=0, bias_force=0, bias_torque=0)
    _, on = _readings(flat, 3)
    assert on[-1].wrench[2] == pytest.approx(-flat.payload_error * 9.81)
    by = dataclasses.replace(flat, sign="by_arm")
    sb, r = _readings(by, 3)
    assert r[-1].wrench[2] == pytest.approx(flat.payload_error * 9.81)
    assert sb.on_arm(r[-1])[2] == pytest.approx(-flat.payload_error * 9.81)


def test_a_true_step_shows_one_reading_later():
    m = WrenchModel(noise_force=0, noise_torque=0, drift_force=0, drift_torque=0, bias_force=0, bias_torque=0,
                    payload_error=0)
    s = WrenchSensor(m, np.random.default_rng(0))
    seen = []
    for k in range(12):
        t = k * 0.005
        true = np.array([0, 0, 10.0 if t >= 0.02 else 0.0, 0, 0, 0])
        if s.update(t, true, np.zeros(7)):
            seen.append((round(t, 3), s.latest.wrench[2]))
    assert seen[0] == (0.01, 0.0)
    first = next(t for t, f in seen if f == 10.0)
    assert first == pytest.approx(0.03)              # stepped at 0.02, published a cycle later


# ---------------------------------------------------------------------- the guard
def test_one_noisy_reading_does_not_stop_a_guarded_move():
    g = ForceGuard(15.0, GuardSettings(samples=3))
    g.start([np.zeros(6)])
    spike = np.array([0, 0, 30.0, 0, 0, 0])
    for w in (np.zeros(6), spike, np.zeros(6), spike, spike, np.zeros(6)):
        assert not g.feed(w)
    assert g.peak == 0.0
    for _ in range(3):
        g.feed(np.array([0, 0, 20.0, 0, 0, 0]))
    assert g.tripped and g.peak == pytest.approx(20.0)


def test_the_guard_reads_against_its_bias_and_rebiases():
    g = ForceGuard(15.0, GuardSettings(samples=2, bias_samples=2))
    g.start([np.array([0, 0, 8.0, 0, 0, 0])] * 2)
    for _ in range(3):
        g.feed(np.array([0, 0, 20.0, 0, 0, 0]))     # 12 N over the bias: below the limit
    assert not g.tripped and g.peak == pytest.approx(12.0)
    g.rebias()
    for _ in range(2):
        g.feed(np.array([0, 0, 19.0, 0, 0, 0]))
    assert np.allclose(g.bias[:3], [0, 0, 19.0])
    for _ in range(2):
        g.feed(np.array([0, 0, 35.0, 0, 0, 0]))
    assert g.tripped
    assert np.allclose(g.contact(np.array([0, 0, 35.0, 0, 0, 0]))[:3], [0, 0, 16.0])


def test_a_rebias_is_given_up_where_a_contact_begins_during_it():
    """A re-bias that meets a rising force (a tip lands within the bias's readings) keeps the
    bias it had, instead of hiding part of the contact in the new one."""
    g = ForceGuard(15.0, GuardSettings(samples=2, bias_samples=6))
    g.start([np.zeros(6)] * 2)
    g.rebias()
    for f in (0.5, 0.0, 0.4, 3.0, 6.0, 9.0):           # a contact builds up within the window
        g.feed(np.array([0, 0, f, 0, 0, 0]))
    assert np.allclose(g.bias, 0.0)
    for _ in range(2):
        g.feed(np.array([0, 0, 16.0, 0, 0, 0]))
    assert g.tripped                                     # against the old bias: 16 N > 15 N


def test_guard_settings_are_validated():
    with pytest.raises(FidelityError, match="guard.samples must be a whole number"):
        GuardSettings(samples=0)
    with pytest.raises(FidelityError, match="guard.max_age"):
        GuardSettings(max_age=0.0)


# ---------------------------------------------------------------------- what the noise allows
def test_a_touch_is_read_only_where_the_noise_leaves_it_inside_the_tip():
    fingers = FingerGeometry.of(SetupConfig.from_yaml().robot.arm().gripper)
    exact = WrenchNoise(0.0, 0.0, 0)
    baxter = WrenchNoise(1.5, 0.2, 50, averaged=10)
    rough = WrenchNoise(1.5, 0.6, 50, averaged=1)
    touch = np.array([0.0, 0.0, 18.0, 0.1, 0.0, 0.0])
    assert unreadable_touch(touch, exact, fingers) is None
    assert unreadable_touch(touch, baxter, fingers) is None
    assert 2 * touch_uncertainty(baxter, 18.0, fingers) < fingers.tip_size / 2
    why = unreadable_touch(touch, rough, fingers)
    assert why is not None and "wider than half the 18 mm tip" in why
    assert "not measured" in unreadable_touch(touch, None, fingers)
    assert unreadable_push(3.0, baxter) is None
    assert "within 3 sigma" in unreadable_push(1.2, baxter)
    # the bias subtracted from a stop's mean has noise of its own: five readings of it would
    # leave Baxter's noise too wide for a touch, the guard's twenty do not
    assert unreadable_touch(touch, WrenchNoise(1.5, 0.2, 50, averaged=25, bias_averaged=20), fingers) is None
    assert "less a bias of 5" in unreadable_touch(touch, WrenchNoise(1.5, 0.2, 50, averaged=25, bias_averaged=5),
                                                  fingers)


@pytest.mark.parametrize("held", [18.0, 5.0], ids=["held-at-the-stop-force", "relaxed-when-held"])
def test_a_touch_s_stated_uncertainty_is_what_the_guard_s_readings_give(held):
    """The contact point a guarded stop's wrench gives (``touch_point`` of ``ForceGuard.touch``:
    a bias of ``bias_samples`` readings before the touch, the readings that pressed up to the
    stop, ``average_samples`` with the arm held, from Baxter's wrench model) scatters as
    ``touch_uncertainty`` says for the touch's effective count of readings, about the true
    point: what the recoveries' noise tests and ``TouchNote.spread`` rely on.  Where the held
    arm relaxes the press (to 5 N here) the pressing readings carry the estimate, and its
    stated spread is narrower than the held readings' alone would give."""
    from twin.finger_clearance import touch_point

    model, settings = WrenchModel(), GuardSettings()
    fingers = FingerGeometry.of(SetupConfig.from_yaml().robot.arm().gripper)
    r = np.array([0.025, 0.0, -fingers.tip_below_tcp])           # a tip 25 mm out along +x

    def at(force: float) -> np.ndarray:
        f = np.array([0.0, 0.0, force])
        return np.concatenate([f, np.cross(r, f)])

    q = np.linspace(-0.5, 0.5, 7)
    points, stated = [], []
    for k in range(300):
        sensor, guard = WrenchSensor(model, np.random.default_rng(k)), ForceGuard(15.0, settings)
        t = 0.0
        guard.rebias()
        while guard._collecting:
            t += model.period
            if sensor.update(t, np.zeros(6), q):
                guard.feed(sensor.on_arm(sensor.latest))
        force = 0.0
        while not guard.tripped:                 # the press builds up 3 N a reading to the stop
            t += model.period
            force = min(force + 3.0, 18.0)
            if sensor.update(t, at(force), q):
                guard.feed(sensor.on_arm(sensor.latest))
        still = []
        while len(still) < settings.average_samples:
            t += model.period
            if sensor.update(t, at(held), q):
                still.append(sensor.on_arm(sensor.latest))
        touch = guard.touch(still)
        points.append(touch_point(touch.wrench, 0.0, fingers))
        noise = WrenchNoise(model.noise_force, model.noise_torque, 300, averaged=settings.average_samples,
                            bias_averaged=settings.bias_samples).at(touch.readings)
        stated.append(touch_uncertainty(noise, touch.wrench[2], fingers))
    points, sigma = np.array(points), float(np.mean(stated))
    assert abs(points.mean() - 0.025) < 0.3 * sigma
    assert 0.6 * sigma < points.std() < 1.15 * sigma, (points.std(), sigma)
    held_alone = WrenchNoise(model.noise_force, model.noise_torque, 300, averaged=settings.average_samples,
                             bias_averaged=settings.bias_samples)
    if held < 15.0:
        assert sigma < 0.8 * touch_uncertainty(held_alone, held, fingers)


def test_a_touch_s_wrench_weighs_each_reading_by_its_force():
    """``ForceGuard.touch``: the readings that pressed and the held ones, weighed by their force,
    so that torque over force is the least-squares contact point; the effective count is the
    weights'."""
    g = ForceGuard(10.0, GuardSettings(samples=2, bias_samples=2))
    g.start([np.array([0, 0, 1.0, 0, 0, 0])] * 2)
    for f in (2.0, 4.0, 13.0, 17.0, 17.0):       # 3 N (less the bias) does not press; 12 and 16 N do
        g.feed(np.array([0, 0, f, 0.02 * (f - 1.0), 0, 0]))
    assert g.tripped and len(g.pressed) == 3
    touch = g.touch([np.array([0, 0, 5.0, 0.08, 0, 0])] * 4)     # held: relaxed to 4 N less the bias
    f = np.array([12.0, 16.0, 16.0, 4.0, 4.0, 4.0, 4.0])
    assert touch.wrench[3] / touch.wrench[2] == pytest.approx(0.02)
    assert touch.wrench[2] == pytest.approx((f * f).sum() / f.sum())
    assert touch.readings == pytest.approx(f.sum() ** 2 / (f * f).sum())
    g.rebias()
    assert len(g.pressed) == 0


# ---------------------------------------------------------------------- the twin's driver
@pytest.fixture(scope="module")
def baxter_twin(setup_config):
    from twin.config import SceneConfig
    from twin.drivers import create_driver
    from twin.sim.world import World

    assert setup_config.fidelity.wrench is not None
    with World(setup_config.robot, SceneConfig(finger_stiffness=3e4)) as w:
        d = create_driver(setup_config, world=w)
        with d:
            yield w, d


def test_the_driver_measures_the_wrench_noise_at_connect(baxter_twin):
    w, d = baxter_twin
    n = d.wrench_noise("right")
    m = d.fidelity.wrench
    assert n.samples >= 40 and n.averaged == d.guard_settings.average_samples
    assert n.bias_averaged == d.guard_settings.bias_samples
    assert n.force == pytest.approx(m.noise_force, rel=0.35)
    assert n.torque == pytest.approx(m.noise_torque, rel=0.35)


@pytest.mark.parametrize("n", [12, pytest.param(50, marks=pytest.mark.slow)])
def test_guarded_descents_in_free_space_never_stop(baxter_twin, n):
    """The descent as the executive plans it (a fast stretch, then the slow guarded one with the
    bias taken afresh), ``n`` times over the empty table with the model's noise, bias and drift:
    not one stops on the wrench alone (12 in the default run, 50 among the slow tests)."""
    from twin.executive.planner import plan_guarded, straight_line
    from twin.executive.settings import ExecutiveConfig
    from twin.ik import top_down_pose
    from twin.trajectory import plan_joint_motion, plan_path

    w, d = baxter_twin
    w.remove_objects()
    arm, kin, c = d.arm_config("right"), d.kinematics["right"], ExecutiveConfig()
    rng = np.random.default_rng(5)
    stops = []
    top = w.table_top_z + 0.10
    for k in range(n):
        xy = np.array([rng.uniform(0.62, 0.72), rng.uniform(-0.30, -0.15)])
        pre, split, low = (np.r_[xy, top + 0.08], np.r_[xy, top + 0.015], np.r_[xy, top - 0.005])
        yaw = 0.0 if k % 2 == 0 else math.pi / 2
        # to the next pre-grasp pose: from the last descent's end (from neutral the first time)
        q_pre = kin.ik(top_down_pose(pre, yaw), seed=d.joint_positions("right"), rest=np.array(arm.neutral)).q
        d.execute_trajectory("right", plan_joint_motion(arm, d.joint_positions("right"), q_pre))
        fast = straight_line(kin, c, pre, split, yaw, d.joint_positions("right"))
        slow = straight_line(kin, c, split, low, yaw, fast[-1])
        f = plan_path(arm, fast)
        descent = dataclasses.replace(f + plan_guarded(arm, slow, split, low, c), rebias_at=len(f.positions) - 1)
        r = d.execute_trajectory("right", descent, stop_force=c.guard_force)
        if r.stopped_by_contact:
            stops.append((k, r.message))
        assert r.peak_force < c.guard_force
    assert stops == []
    d.execute_trajectory("right", plan_joint_motion(arm, d.joint_positions("right"), arm.neutral))


def test_the_fingers_move_together_and_report_in_steps(baxter_twin):
    w, d = baxter_twin
    g = d.arm_config("right").gripper
    d.gripper_close("right")
    q, _ = w.joint_states(g.joints)
    assert q[1] == pytest.approx(g.mimic.multiplier * q[0], abs=2e-4)      # the linkage
    d.gripper_open("right")
    q, _ = w.joint_states(g.joints)
    assert q[1] == pytest.approx(g.mimic.multiplier * q[0], abs=2e-4)
    step = g.gap_from_travel(0.01 * g.finger_travel) - g.gap_from_travel(0.0)
    opening = d.gripper_opening("right") - g.gap_from_travel(0.0)
    assert opening / step == pytest.approx(round(opening / step), abs=1e-6)


def test_objects_get_the_pads_friction_of_their_material(baxter_twin):
    from twin.objects import load_object_set

    w, d = baxter_twin
    spec = load_object_set("set1").get("jenga_block")
    w.remove_objects()
    placed = w.add_object(spec, (0.7, -0.2), 0.0)
    try:
        assert spec.material == "wood"
        assert w.client.getDynamicsInfo(placed.body, -1)[1] == pytest.approx(PAD_FRICTION["wood"])
        tip = w.link_index["r_gripper_l_finger_tip"]
        assert w.client.getDynamicsInfo(w.robot, tip)[1] == pytest.approx(1.0)
    finally:
        w.remove_objects()


def test_the_ideal_setup_differs_from_the_default_only_in_its_profile():
    from twin import paths

    base = SetupConfig.from_yaml(paths.CONFIGS_DIR / "sim.yaml")
    ideal = SetupConfig.from_yaml(paths.CONFIGS_DIR / "sim_ideal.yaml")
    assert ideal.fidelity == Fidelity.ideal() and base.fidelity == Fidelity.baxter()
    assert {k: v for k, v in ideal.raw.items() if k != "fidelity"} == {k: v for k, v in base.raw.items() if k != "fidelity"}


def test_the_arm_sags_under_its_weight_and_says_so(baxter_twin):
    """The series-elastic joints give under the arm's weight: a pose commanded over the table is
    reached a millimetre or two low, and the joints the robot reads show where it really is."""
    from twin.ik import top_down_pose
    from twin.trajectory import plan_joint_motion

    w, d = baxter_twin
    arm, kin = d.arm_config("right"), d.kinematics["right"]
    target = np.array([0.7, -0.25, w.table_top_z + 0.05])
    goal = kin.ik(top_down_pose(target, 0.0), rest=np.array(arm.neutral)).q
    d.execute_trajectory("right", plan_joint_motion(arm, d.joint_positions("right"), goal))
    d.wait(0.3)
    low = kin.fk(goal)[2, 3] - w.link_pose("right_gripper")[2, 3]
    assert 0.0005 < low < 0.004
    read = np.mean([kin.fk(d.joint_positions("right"))[:3, 3] for _ in range(20)], axis=0)
    assert np.linalg.norm(read - w.link_pose("right_gripper")[:3, 3]) < 0.001
    d.execute_trajectory("right", plan_joint_motion(arm, d.joint_positions("right"), arm.neutral))


def test_the_emulator_s_arm_sags_as_the_twin_s_driver_does(setup_config):
    """``twin.emulate`` follows joint commands with the same arm model (``Sag``): a pose over the
    table commanded through its servo is reached a millimetre or two low, as the driver's is, and
    held where it is when the command stops (no creeping lower); without a model it is reached."""
    from twin.ik import Kinematics, top_down_pose
    from twin.sim.emulator import ArmServo
    from twin.sim.world import World

    arm = setup_config.robot.arm("right")
    kin = Kinematics(setup_config.robot, "right")
    with World(setup_config.robot, setup_config.scene) as w:
        goal = kin.ik(top_down_pose(np.array([0.7, -0.25, w.table_top_z + 0.05]), 0.0), rest=np.array(arm.neutral)).q
        lows = []
        for model in (setup_config.fidelity.arm, None):
            servo = ArmServo(w, arm, 0.05, model)
            servo.speed_ratio = 1.0
            assert servo.command(arm.joints, goal, 0.0) is None
            for _ in range(int(3.0 / w.scene.time_step)):
                servo.update(w.scene.time_step, 0.0, True)
                w.step()
            lows.append(kin.fk(goal)[2, 3] - w.link_pose("right_gripper")[2, 3])
            servo.hold()                                   # the command gone: held where it is
            z = w.link_pose("right_gripper")[2, 3]
            for _ in range(int(1.0 / w.scene.time_step)):
                servo.update(w.scene.time_step, 10.0, True)
                w.step()
            assert abs(w.link_pose("right_gripper")[2, 3] - z) < 2e-4
    sagged, stiff = lows
    assert 0.0005 < sagged < 0.004 and abs(stiff) < 0.0003, lows
    kin.close()


def test_a_sensor_nobody_read_for_a_while_starts_fresh():
    """Between moves nobody reads the wrench: the first reading after a gap is taken then (not a
    queued one from before), and the drift has moved on as over the whole gap."""
    m = WrenchModel(noise_force=0, noise_torque=0, bias_force=0, bias_torque=0, payload_error=0,
                    drift_force=1.0, drift_time=1.0)
    s = WrenchSensor(m, np.random.default_rng(3))
    for k in range(4):
        s.update(k * 0.01, np.zeros(6), np.zeros(7))
    assert not s.update(5.0, np.array([0, 0, 7.0, 0, 0, 0]), np.zeros(7))    # one cycle late
    assert s.update(5.01, np.array([0, 0, 7.0, 0, 0, 0]), np.zeros(7))
    assert s.latest.stamp == 5.0 and abs(s.latest.wrench[2] - 7.0) < 5 * m.drift_force
