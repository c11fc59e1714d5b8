"""Baxter as it is: the sensor, gripper, arm, contact and camera models that the twin's simulated
robot (``twin.sim.driver``) and its ROS emulator (``twin.emulate``) share, so that the executive
meets in the twin what it will meet on the robot.

Two profiles (the setup file's ``fidelity:`` section, ``twin.config.SetupConfig.fidelity``):

* ``baxter`` (the default in ``configs/sim.yaml``): the endpoint wrench as Baxter estimates it from
  its joint torques (a pose-dependent bias, white noise, a slow drift, a payload term, published at
  100 Hz a cycle late, in the base frame as the force on the arm); the electric gripper's two
  fingers coupled by its linkage with one force limit for the pair and its position reported in
  whole percent; rubber finger pads with the friction their materials give; the D435's invalid
  pixels and 1 mm steps.
* ``ideal``: the twin before this model: the exact contact wrench every physics step, fingers
  driven and force-limited one by one (PyBullet ignores the URDF's mimic joint), the robot file's
  finger friction multiplied by each object's, a noise-only depth image.  For comparison.

Each figure below says where it comes from.  Where no published figure exists (Rethink published
no noise or bias figure for the endpoint wrench, nor the gripper's position resolution), the value
is an assumption of the order reported for torque-estimated wrenches, and ``python -m
twin.wrenchcheck`` measures it on the robot, standing still, to replace it.

A setup file picks a profile and may override any item or switch it off::

    fidelity:
      profile: baxter
      wrench: {noise_force: 2.0}     # one figure changed
      gripper: off                   # this item as in the ideal profile
"""
from __future__ import annotations

import collections
import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

PROFILES = ("baxter", "ideal")
GRAVITY = 9.81          # m/s^2


class FidelityError(ValueError):
    """A ``fidelity:`` section that cannot be read (names the key and the value)."""


# ---------------------------------------------------------------------- the models
@dataclass(frozen=True)
class WrenchModel:
    """Baxter's endpoint wrench (``endpoint_state.wrench``), estimated from the joint torques of its
    series-elastic actuators.  Per axis, in the base frame::

        reading(t) = sign * (true(t - delay) + bias(q) + drift(t) + payload + noise)

    ``bias(q)`` is smooth in the arm's joints (a fixed mixture of sin q_i and cos q_i, seeded by
    ``seed``: one robot keeps its offsets), ``drift`` an Ornstein-Uhlenbeck process of time constant
    ``drift_time``, ``payload`` the weight of ``payload_error`` kg that the robot's gravity model
    gets wrong, ``noise`` white.  No published figures exist for any of these (the SDK documents no
    frame, sign or accuracy); the defaults are of the order of the offsets (several N, changing with
    the pose), noise (1-2 N, a few tenths of a N m) that torque-estimated wrenches of this kind show.
    Measure them on the robot with ``python -m twin.wrenchcheck``.
    """

    bias_force: float = 4.0          # N, RMS per axis of the pose-dependent offset over the joint range
    bias_torque: float = 0.4         # N m, the same for the torque
    noise_force: float = 1.5         # N, 1 sigma per axis per reading
    noise_torque: float = 0.2        # N m, 1 sigma per axis per reading
    drift_force: float = 0.5         # N, 1 sigma of the slow drift (stationary)
    drift_torque: float = 0.05       # N m
    drift_time: float = 60.0         # s, the drift's time constant
    payload_error: float = 0.05      # kg, the error of the gripper's mass in the robot's gravity model
    rate_hz: float = 100.0           # endpoint_state is published at Baxter's 100 Hz control rate
    delay: float = 0.01              # s, one control cycle between the torques and the message
    sign: str = "on_arm"             # "on_arm": the force the scene exerts on the arm; "by_arm": its opposite
    frame: str = "base"              # "base": Baxter's base frame; "tool": the TCP's (a robot that does
                                     # not publish what the driver assumes: python -m twin.wrenchcheck finds it)
    seed: int = 0                    # the robot's own bias shape

    def __post_init__(self):
        for name in ("bias_force", "bias_torque", "noise_force", "noise_torque", "drift_force",
                     "drift_torque", "payload_error", "delay"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise FidelityError(f"wrench.{name} must be a finite number >= 0, got {v!r}")
        if not (math.isfinite(self.drift_time) and self.drift_time > 0):
            raise FidelityError(f"wrench.drift_time must be > 0 s, got {self.drift_time!r}")
        if not (math.isfinite(self.rate_hz) and 1 <= self.rate_hz <= 1000):
            raise FidelityError(f"wrench.rate_hz must be in [1, 1000] Hz, got {self.rate_hz!r}")
        if self.sign not in ("on_arm", "by_arm"):
            raise FidelityError(f"wrench.sign must be 'on_arm' or 'by_arm', got {self.sign!r}")
        if self.frame not in ("base", "tool"):
            raise FidelityError(f"wrench.frame must be 'base' or 'tool', got {self.frame!r}")

    @property
    def period(self) -> float:
        return 1.0 / self.rate_hz


@dataclass(frozen=True)
class GripperModel:
    """Baxter's electric gripper: one motor drives both fingers through a linkage, so the fingers
    move together (a gear constraint between the two finger joints) and one force limit holds for
    the pair: a close at F newtons squeezes with F, however the object sits, and an object off
    centre is pushed to the middle by the first finger to touch, rather than each finger stopping
    where it meets it.  ``EndEffectorState.position`` is a percentage of the stroke; its resolution
    is not published: ``position_step`` % (assumed)."""

    coupled: bool = True
    position_step: float = 1.0       # %, of the stroke, the reported position's resolution
    coupling_force: float = 200.0    # N, the linkage's strength (the gear constraint's force limit)

    def __post_init__(self):
        if not (math.isfinite(self.position_step) and 0 <= self.position_step <= 10):
            raise FidelityError(f"gripper.position_step must be in [0, 10] %, got {self.position_step!r}")
        if not (math.isfinite(self.coupling_force) and self.coupling_force > 0):
            raise FidelityError(f"gripper.coupling_force must be > 0 N, got {self.coupling_force!r}")

    def quantise(self, fraction_open: float) -> float:
        """A reported opening (0 closed .. 1 open) in the robot's steps."""
        if self.position_step <= 0:
            return fraction_open
        step = self.position_step / 100.0
        return float(np.clip(round(fraction_open / step) * step, 0.0, 1.0))


#: Static friction of the finger pads' rubber on an object's material: the coefficient one contact
#: uses.  Rubber on dry wood 0.7 (hard rubber, dry, static: the standard engineering tables of
#: friction coefficients); rubber on hard plastic and on card have no single tabulated figure:
#: 0.6 and 0.5, the low ends of the ranges quoted for rubber on smooth dry surfaces (the
#: sensitivity run, ``python -m twin.trial --friction-scale 0.6 / 1.4``, brackets them).  Metal
#: (a battery's can) 0.6, rubber on rubber 0.9.
PAD_FRICTION = {"wood": 0.7, "plastic": 0.6, "card": 0.5, "metal": 0.6, "rubber": 0.9}


@dataclass(frozen=True)
class ContactModel:
    """The finger pads' friction per object material (``PAD_FRICTION``), times ``scale`` (the
    sensitivity run).  PyBullet multiplies the two bodies' coefficients, so the pads get 1.0 and
    each object its material's coefficient against rubber: a pad contact then uses exactly that
    figure, and an object on the table the figure times the table's."""

    pad_friction: Mapping[str, float] = field(default_factory=lambda: dict(PAD_FRICTION))
    scale: float = 1.0

    def __post_init__(self):
        for k, v in self.pad_friction.items():
            if not (isinstance(v, (int, float)) and math.isfinite(v) and 0 < v <= 2):
                raise FidelityError(f"contact.pad_friction.{k} must be in (0, 2], got {v!r}")
        if not (math.isfinite(self.scale) and 0 < self.scale <= 3):
            raise FidelityError(f"contact.scale must be in (0, 3], got {self.scale!r}")

    def friction(self, material: str) -> float:
        """The pad-object coefficient for ``material`` (KeyError names the known ones)."""
        if material not in self.pad_friction:
            raise FidelityError(f"no pad friction for material {material!r}; known: {sorted(self.pad_friction)}")
        return float(self.pad_friction[material]) * self.scale


@dataclass(frozen=True)
class ArmModel:
    """Baxter's position mode in the twin:

    * joint commands reach the joints through a first-order lag (``lag``: the controller time
      constant ``twin.emulate`` has always used), no faster than ``speed_ratio`` of each joint's
      velocity limit (Baxter's position-mode speed ratio; None: the real driver's default, 1.5 x
      the setup's ``speed_scale``, at most 1);
    * the series-elastic joints give under load: each settles ``gravity_residual`` of its gravity
      torque over its spring's ``stiffness`` away from the command (Baxter compensates gravity; what
      it leaves is a sag of a few mrad, ~1-2 mm at the TCP);
    * the joint positions the robot reports carry ``joint_noise`` rad of noise (its 14-bit absolute
      encoders: 2 pi / 2^14 = 0.38 mrad per count, read as one count RMS).

    The springs' stiffness and the residual are assumptions of the order of series-elastic
    actuators of this size (several hundred N m/rad at the shoulder and elbow, a few hundred at the
    wrist), not published figures."""

    lag: float = 0.05                # s
    joint_noise: float = 0.0004      # rad, 1 sigma
    speed_ratio: float | None = None
    stiffness: tuple = (800.0, 800.0, 800.0, 800.0, 250.0, 250.0, 250.0)   # N m/rad, s0..w2
    gravity_residual: float = 0.05   # share of the gravity torque the springs carry

    def __post_init__(self):
        for name in ("lag", "joint_noise", "gravity_residual"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0 <= v <= 1):
                raise FidelityError(f"arm.{name} must be in [0, 1], got {v!r}")
        if self.speed_ratio is not None and not (0 < self.speed_ratio <= 1):
            raise FidelityError(f"arm.speed_ratio must be in (0, 1], got {self.speed_ratio!r}")
        k = tuple(self.stiffness)
        if len(k) != 7 or not all(isinstance(x, (int, float)) and x > 0 for x in k):
            raise FidelityError(f"arm.stiffness must be 7 positive stiffnesses (N m/rad, s0..w2), got {self.stiffness!r}")
        object.__setattr__(self, "stiffness", tuple(float(x) for x in k))

    def sag(self, gravity_torque: np.ndarray) -> np.ndarray:
        """rad per joint the arm settles away from its command under ``gravity_torque`` (N m):
        down with the load, as the springs give."""
        return -self.gravity_residual * np.asarray(gravity_torque, dtype=float) / np.array(self.stiffness)


class Sag:
    """One arm's sag under its own weight (``ArmModel.sag``) at commanded poses, for the twin's
    driver and ``twin.emulate`` alike.  ``gravity_torques(q)`` gives the joints' gravity torques
    (N m) at ``q``; they change slowly with the pose, so a sag computed at one pose serves
    commands within ``REUSE`` rad of it (its change over that is ~1e-5 rad)."""

    REUSE = 0.005

    def __init__(self, model: ArmModel | None, gravity_torques):
        self.model, self.gravity_torques = model, gravity_torques
        self._at: np.ndarray | None = None
        self._sag: np.ndarray | None = None

    def __call__(self, q) -> np.ndarray:
        """rad per joint the arm settles away from a command ``q`` (zeros without a model)."""
        q = np.asarray(q, dtype=float)
        if self.model is None or self.model.gravity_residual <= 0:
            return np.zeros(len(q))
        if self._at is None or np.max(np.abs(self._at - q)) > self.REUSE:
            self._at, self._sag = q.copy(), self.model.sag(self.gravity_torques(q))
        return self._sag


@dataclass(frozen=True)
class Fidelity:
    """One profile: each item a model, or None where the twin is ideal in that respect."""

    profile: str = "baxter"
    wrench: WrenchModel | None = WrenchModel()
    gripper: GripperModel | None = GripperModel()
    contact: ContactModel | None = ContactModel()
    arm: ArmModel | None = ArmModel()
    camera_artefacts: bool = True    # the D435's invalid pixels and 1 mm depth steps

    ITEMS = ("wrench", "gripper", "contact", "arm", "camera_artefacts")

    @classmethod
    def baxter(cls) -> "Fidelity":
        return cls()

    @classmethod
    def ideal(cls) -> "Fidelity":
        return cls("ideal", None, None, None, None, False)

    @classmethod
    def named(cls, profile: str) -> "Fidelity":
        if profile not in PROFILES:
            raise FidelityError(f"fidelity profile must be one of {list(PROFILES)}, got {profile!r}")
        return cls.baxter() if profile == "baxter" else cls.ideal()

    def without(self, item: str) -> "Fidelity":
        """This profile with ``item`` as in the ideal profile (the ablation)."""
        if item not in self.ITEMS:
            raise FidelityError(f"no fidelity item {item!r}; items are {list(self.ITEMS)}")
        return dataclasses.replace(self, **{item: False if item == "camera_artefacts" else None},
                                   profile=f"{self.profile}-{item}")

    def summary(self) -> dict:
        """What a report records of the profile."""
        def item(v):
            return v if isinstance(v, bool) else (None if v is None else dataclasses.asdict(v))
        return {"profile": self.profile, **{k: item(getattr(self, k)) for k in self.ITEMS}}

    @classmethod
    def from_setting(cls, value: Any, where: str = "fidelity") -> "Fidelity":
        """Read a setup file's ``fidelity:`` value: a profile name, or a mapping with ``profile``
        and per-item overrides (a mapping of figures, ``off``/false, or ``on``/true)."""
        if value is None:
            return cls.baxter()
        if isinstance(value, str):
            try:
                return cls.named(value)
            except FidelityError as exc:
                raise FidelityError(f"{where}: {exc}") from None
        if not isinstance(value, Mapping):
            raise FidelityError(f"{where}: must be a profile name {list(PROFILES)} or a mapping, got {value!r}")
        unknown = set(value) - {"profile", *cls.ITEMS}
        if unknown:
            raise FidelityError(f"{where}: unknown keys {sorted(unknown)}; known are "
                                f"{['profile', *cls.ITEMS]}")
        try:
            base = cls.named(value.get("profile", "baxter"))
        except FidelityError as exc:
            raise FidelityError(f"{where}: {exc}") from None
        changes: dict[str, Any] = {}
        models = {"wrench": WrenchModel, "gripper": GripperModel, "contact": ContactModel, "arm": ArmModel}
        for k, v in value.items():
            if k == "profile":
                continue
            if k == "camera_artefacts":
                if not isinstance(v, bool):
                    raise FidelityError(f"{where}: camera_artefacts must be true or false, got {v!r}")
                changes[k] = v
                continue
            if v is False or v == "off":
                changes[k] = None
            elif v is True or v == "on":
                changes[k] = models[k]()
            elif isinstance(v, Mapping):
                start = getattr(base, k) or models[k]()
                names = {f.name for f in dataclasses.fields(models[k])}
                bad = set(v) - names
                if bad:
                    raise FidelityError(f"{where}: {k}: unknown keys {sorted(bad)}; known are {sorted(names)}")
                try:
                    changes[k] = dataclasses.replace(start, **dict(v))
                except FidelityError as exc:
                    raise FidelityError(f"{where}: {exc}") from None
                except TypeError as exc:
                    raise FidelityError(f"{where}: {k}: {exc}") from None
            else:
                raise FidelityError(f"{where}: {k} must be a mapping of figures, on or off, got {v!r}")
        return dataclasses.replace(base, **changes) if changes else base


# ---------------------------------------------------------------------- the wrench as read
@dataclass(frozen=True)
class WrenchReading:
    """One endpoint wrench message: its stamp (s, the robot's clock) and the wrench (6,: N, N m)
    as the robot publishes it (``WrenchModel.sign``)."""

    stamp: float
    wrench: np.ndarray


class WrenchSensor:
    """Baxter's endpoint wrench estimate, driven by the true contact wrench.

    Call ``update(t, true_wrench, q)`` as the physics advances; a reading is taken every
    ``1 / rate_hz`` and published ``delay`` later (``latest``).  Noise and drift are drawn from
    ``rng`` (a callable returning the generator, so a scene that swaps its generator per attempt
    draws from the current one).
    """

    def __init__(self, model: WrenchModel, rng, n_joints: int = 7):
        self.model = model
        self._rng = rng if callable(rng) else (lambda: rng)
        shape = np.random.default_rng(model.seed).standard_normal((6, 2 * n_joints))
        scale = np.array([model.bias_force] * 3 + [model.bias_torque] * 3) / math.sqrt(n_joints)
        self._B = shape * scale[:, None]
        # the model's figures as the arrays each reading uses (a reading is taken 100 times a second)
        self._drift_sd = np.array([model.drift_force] * 3 + [model.drift_torque] * 3)
        self._noise_sd = np.array([model.noise_force] * 3 + [model.noise_torque] * 3)
        self._payload = np.array([0.0, 0.0, -model.payload_error * GRAVITY, 0.0, 0.0, 0.0])
        self._drift = np.zeros(6)
        self._next = None                    # s, when the next reading is taken
        self._last = None                    # s, when the last one was
        self._queue: collections.deque = collections.deque()
        self.latest: WrenchReading | None = None
        #: the last readings published, newest last (a guard's bias at the start of a move)
        self.recent: collections.deque = collections.deque(maxlen=20)
        self._lag_ticks = int(round(model.delay * model.rate_hz))

    def bias(self, q: np.ndarray) -> np.ndarray:
        """The pose-dependent offset (6,) at joints ``q`` (rad)."""
        q = np.asarray(q, dtype=float)
        return self._B @ np.concatenate([np.sin(q), np.cos(q)])

    def due(self, t: float) -> bool:
        """Whether a reading is taken at time ``t`` (s): callers compute the true wrench only then."""
        return self._next is None or t >= self._next - 1e-9

    def update(self, t: float, true_wrench: np.ndarray, q: np.ndarray, R_base_tool: np.ndarray | None = None) -> bool:
        """Take a reading at ``t`` if one is due (``due``); True when a new one was published.
        ``R_base_tool``: the TCP's orientation, for a model that publishes in the tool frame."""
        if not self.due(t):
            return False
        m = self.model
        gap = m.period if self._last is None else t - self._last
        if gap > 2.5 * m.period:            # nobody read it meanwhile: what was queued is stale
            self._queue.clear()
            self._next = t
        self._next = (t if self._next is None else self._next) + m.period
        self._last = t
        rng = self._rng()
        a = math.exp(-max(gap, 0.0) / m.drift_time)      # the drift over the time since the last reading
        self._drift = a * self._drift + math.sqrt(1 - a * a) * self._drift_sd * rng.standard_normal(6)
        noise = self._noise_sd * rng.standard_normal(6)
        w = np.asarray(true_wrench, dtype=float) + self.bias(q) + self._drift + self._payload + noise
        if m.sign == "by_arm":
            w = -w
        if m.frame == "tool" and R_base_tool is not None:
            R = np.asarray(R_base_tool, dtype=float).T
            w = np.concatenate([R @ w[:3], R @ w[3:]])
        self._queue.append(WrenchReading(round(t, 6), w))
        if len(self._queue) <= self._lag_ticks:
            return False
        self.latest = self._queue.popleft()
        self.recent.append(self.latest)
        return True

    def on_arm(self, reading: WrenchReading) -> np.ndarray:
        """A reading as the force the scene exerts on the arm, whatever the robot's sign."""
        return -reading.wrench if self.model.sign == "by_arm" else reading.wrench


# ---------------------------------------------------------------------- the guard
@dataclass(frozen=True)
class GuardSettings:
    """How a guarded move reads the wrench: it stops once the force less the bias stays above
    the limit for ``samples`` consecutive fresh readings; the bias is the mean of the first
    ``bias_samples`` readings after a re-bias (the start of the move and of its slow stretch);
    a reading older than ``max_age`` s is stale (the move faults on a stale wrench rather than
    pressing on blind); at a stop the contact's wrench is read from ``average_samples`` readings
    with the arm held still together with the readings that pressed before it stopped
    (``ForceGuard.touch``).

    The bias is subtracted from the touch's wrench, so its own noise enters the touch's estimate
    too: with Baxter's 0.2 N m a reading, five readings' bias alone would move a 12 N touch's
    contact point by 7.5 mm (1 sigma), twenty by 3.7 mm, forty by 2.6 mm (against the 9 mm of
    half a tip that a re-aim needs two sigma inside).  Forty readings are 0.4 s of the slow
    stretch (5.2 mm of its 15 mm at 13 mm/s); a tip that lands within them gives the re-bias
    up (``ForceGuard.REBIAS_ABANDON``)."""

    samples: int = 2
    bias_samples: int = 40
    max_age: float = 0.05
    average_samples: int = 25

    def __post_init__(self):
        for name in ("samples", "bias_samples", "average_samples"):
            v = getattr(self, name)
            if not (isinstance(v, int) and 1 <= v <= 200):
                raise FidelityError(f"guard.{name} must be a whole number in [1, 200], got {v!r}")
        if not (math.isfinite(self.max_age) and 0 < self.max_age <= 1):
            raise FidelityError(f"guard.max_age must be in (0, 1] s, got {self.max_age!r}")


class ForceGuard:
    """Consecutive-sample force guard over a bias taken when told (``rebias``).

    Feed it every new reading (``feed``, the wrench as the force on the arm); ``tripped`` once the
    force less the bias stays above ``limit`` N for ``settings.samples`` readings in a row;
    ``peak`` is the largest such sustained level (the least of the last ``samples`` forces) since
    the last re-bias, so one noisy reading neither stops the move nor counts as a push, and a
    descent's peak is its slow stretch's.
    """

    def __init__(self, limit: float | None, settings: GuardSettings = GuardSettings()):
        self.limit, self.settings = limit, settings
        self.bias: np.ndarray | None = None
        self._collect: list[np.ndarray] = []
        self._recent: collections.deque = collections.deque(maxlen=settings.samples)
        self.peak = 0.0
        self.tripped = False
        self.readings = 0
        #: the readings (less the bias) that pressed since the last re-bias, newest last
        self.pressed: collections.deque = collections.deque(maxlen=self.PRESSED_KEPT)

    def rebias(self) -> None:
        """Take the bias afresh from the next ``bias_samples`` readings (the guard meanwhile
        reads against the bias it had).  ``peak`` starts again: it is the stretch's from here."""
        self._collect = []
        self._recent.clear()
        self.pressed.clear()
        self._collecting = True
        if not self.tripped:
            self.peak = 0.0

    def start(self, readings) -> None:
        """Take the bias from ``readings`` (the wrench as the force on the arm, (k, 6)) read
        before the move, with the arm at rest; with none, from the move's first readings."""
        readings = list(readings)[-self.settings.bias_samples:]
        if readings:
            self.bias = np.mean(np.asarray(readings, dtype=float), axis=0)
            self._collecting = False

    _collecting = True

    def feed(self, wrench_on_arm: np.ndarray) -> bool:
        """One new reading (6,); True once the guard has tripped."""
        self.readings += 1
        w = np.asarray(wrench_on_arm, dtype=float)
        if self._collecting and self._pressing(w):
            # a contact began before the new bias was taken: no free readings left to take it
            # from, and a bias taken now would hide part of the contact's force (the guard would
            # stop late); the bias it had stays
            self._collecting, self._collect = False, []
        if self._collecting:
            self._collect.append(w)
            previous = self.bias
            if len(self._collect) >= self.settings.bias_samples or self.bias is None:
                self.bias = np.mean(self._collect, axis=0)
            if len(self._collect) >= self.settings.bias_samples:
                self._collecting = False
            if previous is None:
                return self.tripped
        force = float(np.linalg.norm(w[:3] - self.bias[:3]))
        self._recent.append(force)
        if self.limit is not None and force > self.PRESSING * self.limit:
            self.pressed.append(w - self.bias)
        if len(self._recent) == self._recent.maxlen:
            level = min(self._recent)
            self.peak = max(self.peak, level)
            if self.limit is not None and level > self.limit:
                self.tripped = True
        return self.tripped

    #: a re-bias is given up where a reading rises this part of the limit above its first readings
    #: (a contact begins; a bias that changed since the last one is a constant offset, and is taken)
    REBIAS_ABANDON = 0.5
    REBIAS_FIRST = 3

    def _pressing(self, w: np.ndarray) -> bool:
        if self.limit is None or len(self._collect) < self.REBIAS_FIRST:
            return False
        first = np.mean(self._collect[:self.REBIAS_FIRST], axis=0)
        return float(np.linalg.norm(w[:3] - first[:3])) > self.REBIAS_ABANDON * self.limit

    def contact(self, wrench_on_arm: np.ndarray) -> np.ndarray:
        """A reading (or a mean of readings) less the bias: the contact's wrench (6,)."""
        return np.asarray(wrench_on_arm, dtype=float) - (self.bias if self.bias is not None else 0.0)

    #: a reading whose force (less the bias) is over this part of the limit pressed on the contact
    #: and counts toward the touch's wrench (``touch``); the last ``PRESSED_KEPT`` are kept
    PRESSING = 0.5
    PRESSED_KEPT = 50

    def touch(self, still) -> "TouchWrench":
        """The contact's wrench at a stop from ``still``, readings taken with the arm held (as the
        force on the arm, (k, 6)), and the readings that pressed before it stopped (``pressed``).

        A held arm gives way: where the stop's command is the joints as measured, the press
        relaxes (Baxter's series-elastic joints unwind toward the command), on the twin from the
        guard's 15-17 N to 4-13 N.  The contact point is torque over force, so what counts is the
        force a reading carries: the wrench is the force-weighted mean of all of them, whose
        torque over force is the least-squares contact point (sum F_i t_i / sum F_i^2), and its
        ``readings`` the weights' effective count, (sum F_i)^2 / sum F_i^2, for the noise."""
        still = [self.contact(w) for w in still]
        every = list(self.pressed) + still
        if not every:
            raise ValueError("a touch's wrench needs at least one reading")
        w = np.asarray(every, dtype=float)
        f = np.linalg.norm(w[:, :3], axis=1)
        if f.sum() <= 0:
            return TouchWrench(w.mean(axis=0), float(len(w)))
        return TouchWrench((f[:, None] * w).sum(axis=0) / f.sum(), float(f.sum() ** 2 / (f * f).sum()))


@dataclass(frozen=True)
class TouchWrench:
    """A guarded stop's contact wrench (6,: N, N m, as the force on the arm, less the bias) and
    how many readings' worth of noise averaging it carries (``WrenchNoise.averaged``)."""

    wrench: np.ndarray
    readings: float


@dataclass(frozen=True)
class WrenchNoise:
    """The wrench's noise measured standing still: 1 sigma per axis, the larger of the three
    axes (N, N m), from ``samples`` readings."""

    force: float
    torque: float
    samples: int
    averaged: float = 1        # a guarded stop's contact wrench is the mean of this many readings
                               # (``ForceGuard.touch``: their effective count)
    bias_averaged: int = 0     # ... less a bias that is the mean of this many (0: a bias without noise)

    @property
    def averaging(self) -> float:
        """The factor (<= 1) by which a guarded stop's contact wrench has less noise than one
        reading: its mean's noise and its bias's together."""
        var = 1.0 / max(self.averaged, 1) + (1.0 / self.bias_averaged if self.bias_averaged > 0 else 0.0)
        return math.sqrt(var)

    @property
    def exact(self) -> bool:
        return self.force == 0.0 and self.torque == 0.0

    def at(self, readings: float | None) -> "WrenchNoise":
        """This noise for a stop whose wrench averaged ``readings`` readings (its effective
        count, ``ExecutionResult.contact_readings``; None: the ``averaged`` stated at connect)."""
        if readings is None:
            return self
        return dataclasses.replace(self, averaged=float(readings))

    @classmethod
    def of(cls, readings, averaged: int = 1, bias_averaged: int = 0) -> "WrenchNoise":
        w = np.asarray(readings, dtype=float)
        if w.ndim != 2 or w.shape[1] != 6 or len(w) < 3:
            raise ValueError(f"need at least 3 wrench readings of 6 values, got shape {w.shape}")
        sd = w.std(axis=0, ddof=1)
        return cls(float(sd[:3].max()), float(sd[3:].max()), len(w), averaged, bias_averaged)
