"""The wrench check: is Baxter's endpoint wrench what the force guard and the touch re-aim assume?

Baxter estimates ``endpoint_state.wrench`` from its joint torques; Rethink documents neither its
frame nor its sign, nor its noise.  The guard needs its noise to be small against
``executive.guard_force``, and the touch re-aim reads where a finger touched from the torque over
the force, which is only right in Baxter's base frame with the sign the driver assumes
(``driver.wrench``: ``on_arm``, the force the scene exerts on the arm, or ``by_arm``).  This
walks the operator through a check by hand, with the arm enabled and holding still (the driver
connects read-only: it never moves the arm; enable the robot first):

1. standing still (``--still`` s, 1 by default): the wrench's bias and noise, its rate and age;
2. three pushes on the finger tips, about 10 N each (a firm press, a kilogram's weight): up, away
   from the robot (+x of the base) and to the robot's left (+y), each held while the driver reads
   half a second and compared with the readings just before and after;
3. the verdict: the frame (each push shows along its own axis: Baxter's base frame), the sign,
   and whether the torque, moved to the TCP, says the pushes were at the finger tips (within
   ``MAX_LEVER``): only then does the re-aim's contact point mean anything.

When all of it holds, the setup file gets ``driver.wrench`` (the sign found) and
``executive.touch_retries: 3`` (``configs/real.yaml`` ships with 0: a descent stopped on an
object's top is reported blocked until this check has passed); otherwise nothing is written and
the check says what it saw.  ``--operator emulator`` lets the twin emulating Baxter push
(``/twin/emulator/push``), for rehearsing and for the tests.

    python -m twin.wrenchcheck --config configs/real.yaml [--arm right] [--force 10] [--dry-run]
"""
from __future__ import annotations

import argparse
import dataclasses
import logging
import sys
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from twin.config import DEFAULT_TOUCH_RETRIES, ConfigError, SetupConfig, write_setting

log = logging.getLogger(__name__)

#: The pushes, in the base frame: what the operator is asked, and the direction.
PUSHES = (("up, toward the ceiling", (0.0, 0.0, 1.0)),
          ("away from the robot (forward, +x of the base)", (1.0, 0.0, 0.0)),
          ("to the robot's left (+y of the base)", (0.0, 1.0, 0.0)))
#: N: a push must change the force by at least this much (and by 5 noise sigmas) to be read.
MIN_PUSH = 3.0
#: The cosine a push's measured force must make with its axis, sign aside, for the base frame.
MIN_ALIGNMENT = 0.85
#: m: the torque about the TCP over the force, at most this: the push was at the finger tips.
MAX_LEVER = 0.04
#: ``executive.touch_retries`` written once the check has passed (the simulated twin's default).
TOUCH_RETRIES_CHECKED = DEFAULT_TOUCH_RETRIES


@dataclass
class Stillness:
    """The wrench standing still: mean (bias) and 1-sigma per axis (N, N m about the TCP)."""

    bias: np.ndarray
    sigma: np.ndarray
    samples: int
    rate_hz: float

    @classmethod
    def of(cls, readings: np.ndarray, seconds: float) -> "Stillness":
        w = np.asarray(readings, dtype=float)
        if len(w) < 10:
            raise ValueError(f"only {len(w)} endpoint wrenches in {seconds:g} s: is endpoint_state published "
                             "(about 100 Hz on Baxter)?")
        return cls(w.mean(axis=0), w.std(axis=0, ddof=1), len(w), len(w) / seconds)


@dataclass
class Push:
    """One push: its direction (base frame) and the wrench it added (N, N m about the TCP)."""

    name: str
    direction: np.ndarray
    delta: np.ndarray

    @property
    def force(self) -> float:
        return float(np.linalg.norm(self.delta[:3]))

    @property
    def alignment(self) -> float:
        """Cosine of the measured force with the push's axis (signed: + along, - against)."""
        return float(np.dot(self.delta[:3], self.direction) / max(self.force, 1e-9))

    @property
    def lever(self) -> float:
        """m: the torque about the TCP over the force, how far from the TCP the push acted."""
        return float(np.linalg.norm(self.delta[3:]) / max(self.force, 1e-9))


@dataclass
class Verdict:
    passed: bool
    sign: str | None           # "on_arm" / "by_arm", None when the frame is not the base frame
    lines: list[str]


def judge(still: Stillness, pushes: list[Push], guard_force: float | None) -> Verdict:
    """Frame, sign and torque from the pushes; what each says."""
    lines = [f"standing still: {still.samples} wrenches at {still.rate_hz:.0f} Hz; bias "
             f"{np.round(still.bias[:3], 2).tolist()} N, {np.round(still.bias[3:], 3).tolist()} N m; noise "
             f"{still.sigma[:3].max():.2f} N, {still.sigma[3:].max():.3f} N m (1 sigma, worst axis)"]
    ok = True
    if guard_force is not None and 3 * still.sigma[:3].max() > guard_force / 2:
        lines.append(f"FAIL noise: 3 sigma ({3 * still.sigma[:3].max():.1f} N) is over half the guard force "
                     f"({guard_force:g} N): the guard would stop on noise")
        ok = False
    signs = []
    for p in pushes:
        weak = max(MIN_PUSH, 5 * still.sigma[:3].max())
        head = (f"push {p.name}: {p.force:.1f} N, {np.round(p.delta[:3], 1).tolist()} N, alignment {p.alignment:+.2f}, "
                f"torque at the TCP {np.linalg.norm(p.delta[3:]):.2f} N m ({1e3 * p.lever:.0f} mm lever)")
        if p.force < weak:
            lines.append(f"FAIL {head}: weaker than {weak:.1f} N: push harder, or is the arm enabled and holding?")
            ok = False
            continue
        if abs(p.alignment) < MIN_ALIGNMENT:
            lines.append(f"FAIL {head}: the force is not along the push's axis: the wrench is not in the base "
                         "frame (a tool frame?), or the push was not along the axis")
            ok = False
            continue
        signs.append("on_arm" if p.alignment > 0 else "by_arm")
        if p.lever > MAX_LEVER:
            lines.append(f"FAIL {head}: the torque says the push acted {1e3 * p.lever:.0f} mm from the TCP (more than "
                         f"{1e3 * MAX_LEVER:.0f} mm): the torque's frame or sign differs from the force's, or the "
                         "push was not at the finger tips")
            ok = False
            continue
        lines.append(f"ok   {head}")
    sign = signs[0] if signs and len(set(signs)) == 1 else None
    if len(set(signs)) > 1:
        lines.append(f"FAIL sign: the pushes disagree ({', '.join(signs)}): not one frame")
        ok = False
    if sign is not None:
        lines.append(f"sign: {sign} ({'the force the scene exerts on the arm' if sign == 'on_arm' else 'the force the arm exerts'})")
    return Verdict(ok and sign is not None and len(signs) == len(pushes), sign, lines)


class PersonPushes:
    """The operator pushes by hand, asked at the terminal."""

    def __init__(self, ask: Callable[[str], str] = input):
        self.ask = ask

    def push(self, name: str, direction, force: float) -> None:
        self.ask(f"push the finger tips {name} with about {force:g} N (a firm press), hold it, and press Enter ")

    def release(self) -> None:
        self.ask("let go, and press Enter ")


class EmulatorPushes:
    """The twin emulating Baxter pushes (``/twin/emulator/push``: a force in N on the finger tips,
    base frame; zero lets go), on the node the driver started."""

    def __init__(self, settle: float = 0.3, timeout: float = 5.0):
        from twin.ros import import_ros

        ros = import_ros()
        self.Vector3 = ros.geometry_msgs.Vector3
        self.pub = ros.rospy.Publisher("/twin/emulator/push", self.Vector3, queue_size=1, latch=True)
        self.settle = settle
        end = time.monotonic() + timeout
        while self.pub.get_num_connections() == 0:
            if time.monotonic() > end:
                raise ConfigError("no emulator listens on /twin/emulator/push: start python -m twin.emulate "
                                  "on this ROS master")
            time.sleep(0.05)

    def push(self, name: str, direction, force: float) -> None:
        f = force * np.asarray(direction, dtype=float)
        self.pub.publish(self.Vector3(*[float(v) for v in f]))
        time.sleep(self.settle)

    def release(self) -> None:
        self.pub.publish(self.Vector3(0.0, 0.0, 0.0))
        time.sleep(self.settle)


def check(driver, arm: str, pusher, force: float = 10.0, still_s: float = 1.0, push_s: float = 0.5,
          guard_force: float | None = 15.0) -> Verdict:
    """Run the check on a connected driver (``wrench_readings``): still, then each push."""
    print(f"hold still: reading the {arm} arm's endpoint wrench for {still_s:g} s ...")
    still = Stillness.of(driver.wrench_readings(arm, still_s), still_s)
    pushes = []
    for name, direction in PUSHES:
        before = driver.wrench_readings(arm, push_s).mean(axis=0)
        pusher.push(name, direction, force)
        during = driver.wrench_readings(arm, push_s)
        pusher.release()
        after = driver.wrench_readings(arm, push_s).mean(axis=0)
        if len(during) == 0:
            raise ValueError("no endpoint wrench arrived during the push")
        pushes.append(Push(name, np.asarray(direction, float), during.mean(axis=0) - (before + after) / 2))
    return judge(still, pushes, guard_force)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m twin.wrenchcheck", description=__doc__.split("\n\n")[0],
                                epilog=__doc__.split("\n\n", 1)[1], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", required=True, help="the setup file (configs/real.yaml): written when the check passes")
    p.add_argument("--arm", default=None, help="the arm to check (default: the driver's)")
    p.add_argument("--force", type=float, default=10.0, help="N, how hard each push is (default %(default)s)")
    p.add_argument("--still", type=float, default=1.0, help="s, standing still (default %(default)s)")
    p.add_argument("--operator", choices=("person", "emulator"), default="person",
                   help="who pushes: a person at the robot (default), or the twin emulator (rehearsal, tests)")
    p.add_argument("--dry-run", action="store_true", help="check and print, write nothing")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    from twin.drivers import driver_class
    from twin.drivers.base import DriverError
    from twin.ros import RosError

    if not 2.0 <= args.force <= 30.0:
        print(f"error: --force must be 2-30 N, got {args.force}", file=sys.stderr)
        return 2
    if not 0.2 <= args.still <= 10.0:
        print(f"error: --still must be 0.2-10 s, got {args.still}", file=sys.stderr)
        return 2
    try:
        setup = SetupConfig.from_yaml(args.config)
        arm = args.arm or setup.driver.arm
        if setup.driver.type != "baxter":
            raise ConfigError(f"{args.config}: the wrench check reads a robot's endpoint wrench; this setup's "
                              f"driver is {setup.driver.type!r}, not 'baxter' (the twin's wrench is modelled: "
                              "docs/fidelity.md)")
        # The check reads the raw convention: driver.wrench on_arm reports endpoint_state as it comes.
        options = dict(setup.driver.options)
        setup = dataclasses.replace(setup, driver=dataclasses.replace(setup.driver, options={**options, "wrench": "on_arm"}))
        driver = driver_class(setup.driver.type).from_setup(setup, read_only=True)
        with driver:
            status = driver.robot_status()
            if not status.ok:
                raise ConfigError(f"the robot is {status}: the check reads an arm that holds its pose; enable it "
                                  "(rosrun baxter_tools enable_robot.py -e; untucked: rosrun baxter_tools "
                                  "tuck_arms.py -u) and run the check again")
            pusher = EmulatorPushes() if args.operator == "emulator" else PersonPushes()
            verdict = check(driver, arm, pusher, args.force, args.still, guard_force=setup.executive.guard_force)
    except (ConfigError, DriverError, RosError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for line in verdict.lines:
        print(line)
    if not verdict.passed:
        print(f"the wrench check did not pass: {args.config} is left as it is (executive.touch_retries stays "
              f"{setup.executive.touch_retries})")
        return 1
    print("the wrench check passed")
    if not args.dry_run:
        write_setting(args.config, "driver", "wrench", verdict.sign,
                      f"checked by python -m twin.wrenchcheck on {time.strftime('%Y-%m-%d')}")
        write_setting(args.config, "executive", "touch_retries", str(TOUCH_RETRIES_CHECKED),
                      "a touch is re-aimed: the wrench check passed")
        print(f"wrote driver.wrench: {verdict.sign} and executive.touch_retries: {TOUCH_RETRIES_CHECKED} to {args.config}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
