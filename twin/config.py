"""Typed configuration: the robot description, the camera calibration and the setup.

YAML files are parsed into frozen dataclasses that validate themselves; the rest of the code
never digs in raw dictionaries.  Every error names the file and the offending key.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import yaml

from twin import paths
from twin.fidelity import Fidelity, FidelityError
from twin.validation import ConfigError, value, vector


def load_yaml(path: str | Path) -> dict:
    """Read a YAML mapping from ``path``.

    Raises:
        ConfigError: the file is missing, is not valid YAML, or is not a mapping.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: file not found")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML: {exc}") from exc
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level, got {type(data).__name__}")
    return data


def write_setting(path: str | Path, section: str, key: str, value_text: str, comment: str = "") -> str:
    """Set ``section.key`` (two-space indented, as the project's setup files are) to the YAML
    text ``value_text`` in the file at ``path``, keeping its other lines and comments; the new
    text.  A key already there is replaced in place (its line, comment included); a missing one is
    added at the top of its section; an empty ``section: {}`` is opened.

    Raises:
        ConfigError: the file has no ``section``, or the result is not the YAML it should be.
    """
    import re

    path = Path(path)
    text = path.read_text()
    line = f"  {key}: {value_text}" + (f"   # {comment}" if comment else "")
    empty = re.compile(rf"^{re.escape(section)}:\s*\{{\}}\s*$", flags=re.M)
    header = re.compile(rf"^{re.escape(section)}:[ \t]*(#.*)?$", flags=re.M)
    if empty.search(text):
        new = empty.sub(f"{section}:\n" + line.replace("\\", "\\\\"), text, count=1)
    elif header.search(text):
        m = header.search(text)
        head, tail = text[:m.end()], text[m.end():]
        block = re.match(r"((?:\n(?:[ \t]+.*|[ \t]*))*)", tail).group(1)
        old = re.compile(rf"^  {re.escape(key)}:.*$", flags=re.M)
        block = old.sub(lambda _: line, block, count=1) if old.search(block) else "\n" + line + block
        new = head + block + tail[len(re.match(r"((?:\n(?:[ \t]+.*|[ \t]*))*)", tail).group(1)):]
    else:
        raise ConfigError(f"{path}: no '{section}' section to write {key} into")
    doc = yaml.safe_load(new)
    if not isinstance(doc, dict) or not isinstance(doc.get(section), dict) or key not in doc[section]:
        raise ConfigError(f"{path}: writing {section}.{key} did not give valid YAML (is the section "
                          "indented by two spaces?); the file is left as it was")
    path.write_text(new)
    return new


# --------------------------------------------------------------------------------------
# Robot description
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class JointLimit:
    """Limits of one revolute joint: radians, rad/s, rad/s^2, rad/s^3, N m."""

    lower: float
    upper: float
    velocity: float
    acceleration: float
    jerk: float
    effort: float

    def __post_init__(self):
        if not self.lower < self.upper:
            raise ConfigError(f"joint limit lower {self.lower} must be below upper {self.upper}")
        for name in ("velocity", "acceleration", "jerk", "effort"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"joint limit {name} must be positive, got {getattr(self, name)}")


@dataclass(frozen=True)
class Mimic:
    """``joint`` follows ``of`` as ``q_joint = multiplier * q_of``."""

    joint: str
    of: str
    multiplier: float


@dataclass(frozen=True)
class FingerDimensions:
    """The finger tips and palm as they sweep down around a top-down grasp (the robot file's
    ``gripper.fingers``; ``twin.finger_clearance.FingerGeometry``).  Metres, in the grasp's frame:
    along the closing direction, across it, heights from the TCP."""

    tip_size: float = 0.018          # the half-round tips' size, along and across
    finger_proud: float = 0.0023     # the finger behind the tip beyond the tip's outer face
    tip_below_tcp: float = 0.0053    # the tips' lowest point below the TCP
    palm_half: tuple[float, float] = (0.045, 0.030)   # palm half extents (along, across)
    palm_above_tcp: float = 0.105    # the palm's lowest point above the TCP
    margin: float = 0.001            # added around every footprint (position error)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], where: str) -> "FingerDimensions":
        """Raises ``ConfigError`` naming ``where`` and the key."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ConfigError(f"{where}: unknown keys {sorted(unknown)}; known are {sorted(known)}")
        kw = {k: value(d, k, where, float) for k in known - {"palm_half"} if k in d}
        if "palm_half" in d:
            kw["palm_half"] = tuple(vector(d, "palm_half", where, 2))
        dims = cls(**kw)
        for k in known:
            v = getattr(dims, k)
            if any(x < 0 for x in (v if isinstance(v, tuple) else (v,))):
                raise ConfigError(f"{where}: {k} must not be negative, got {v}")
        return dims


@dataclass(frozen=True)
class GripperConfig:
    """Baxter electric parallel gripper.  Metres and newtons."""

    joints: tuple[str, str]          # (driven finger, mimic finger)
    mimic: Mimic
    finger_travel: float             # m, per finger
    stroke: float                    # m, both fingers
    gap_closed: float                # m, pad-to-pad gap fully closed
    gap_open: float                  # m, pad-to-pad gap fully open
    force_limit: float               # N, per finger
    finger_friction: float
    tcp_offset: float                # m, TCP below the gripper base
    fingers: FingerDimensions = field(default_factory=lambda: FingerDimensions())   # what sweeps down

    def gap_from_travel(self, travel: float) -> float:
        """Pad gap (m) for a finger travel ``travel`` (m, 0 = closed)."""
        return self.gap_closed + (self.gap_open - self.gap_closed) * travel / self.finger_travel

    def travel_from_gap(self, gap: float) -> float:
        """Finger travel (m) that gives a pad gap of ``gap`` (m), clipped to the stroke."""
        t = (gap - self.gap_closed) / (self.gap_open - self.gap_closed) * self.finger_travel
        return float(np.clip(t, 0.0, self.finger_travel))


@dataclass(frozen=True)
class ArmConfig:
    """One arm: joint names in chain order, their limits, named poses and its gripper."""

    side: str
    joints: tuple[str, ...]
    limits: tuple[JointLimit, ...]
    neutral: tuple[float, ...]
    parked: tuple[float, ...]
    tcp_link: str
    gripper: GripperConfig

    @property
    def lower(self) -> np.ndarray:
        return np.array([l.lower for l in self.limits])

    @property
    def upper(self) -> np.ndarray:
        return np.array([l.upper for l in self.limits])

    @property
    def max_velocity(self) -> np.ndarray:
        return np.array([l.velocity for l in self.limits])

    @property
    def max_acceleration(self) -> np.ndarray:
        return np.array([l.acceleration for l in self.limits])

    @property
    def max_jerk(self) -> np.ndarray:
        return np.array([l.jerk for l in self.limits])

    @property
    def max_effort(self) -> np.ndarray:
        return np.array([l.effort for l in self.limits])


@dataclass(frozen=True)
class RobotConfig:
    """The whole robot description (``robots/baxter.yaml``)."""

    name: str
    urdf_package: str
    urdf_path: str
    base_xyz: tuple[float, float, float]
    base_rpy: tuple[float, float, float]
    default_arm: str
    arms: Mapping[str, ArmConfig]
    source: str = ""

    def arm(self, side: str | None = None) -> ArmConfig:
        """Return the config of arm ``side`` (default: the grasping arm)."""
        side = side or self.default_arm
        if side not in self.arms:
            raise ConfigError(f"{self.source}: unknown arm {side!r}; arms are {sorted(self.arms)}")
        return self.arms[side]

    def urdf_file(self) -> Path:
        """Absolute path of the URDF inside its installed package."""
        f = paths.package_share(self.urdf_package) / self.urdf_path
        if not f.is_file():
            raise FileNotFoundError(f"{self.source}: URDF {self.urdf_path} not found in {f.parent}")
        return f

    def mesh_search_path(self) -> Path:
        """Folder to add to PyBullet's search path so ``package://<pkg>/...`` meshes resolve."""
        return paths.package_share(self.urdf_package).parent

    @classmethod
    def from_yaml(cls, path: str | Path | None = None) -> "RobotConfig":
        """Parse a robot description; default ``robots/baxter.yaml``.

        Raises:
            ConfigError: naming the file and the invalid key.
        """
        path = Path(path) if path else paths.ROBOTS_DIR / "baxter.yaml"
        d = load_yaml(path)
        w = str(path)
        urdf = value(d, "urdf", w, dict)
        package = value(urdf, "package", f"{w}: urdf", str)
        upath = value(urdf, "path", f"{w}: urdf", str)
        if Path(upath).is_absolute():
            raise ConfigError(f"{w}: urdf.path must be relative to the package, got {upath!r}")
        base = value(d, "base_pose", w, dict)
        limits_d = value(d, "joint_limits", w, dict)
        neutral_d = value(d, "neutral", w, dict)
        parked_d = value(d, "parked", w, dict, default={})
        g = value(d, "gripper", w, dict)
        arms = {}
        for side, a in value(d, "arms", w, dict).items():
            wa = f"{w}: arms.{side}"
            joints = tuple(value(a, "joints", wa, list))
            if len(joints) != 7:
                raise ConfigError(f"{wa}: expected 7 joints, got {len(joints)}")
            suffixes = [j.split("_", 1)[-1] for j in joints]
            lims, neutral, parked = [], [], []
            for s in suffixes:
                if s not in limits_d:
                    raise ConfigError(f"{w}: joint_limits has no entry {s!r}")
                ld = limits_d[s]
                wl = f"{w}: joint_limits.{s}"
                try:
                    lims.append(JointLimit(**{k: value(ld, k, wl, float) for k in
                                              ("lower", "upper", "velocity", "acceleration",
                                               "jerk", "effort")}))
                except ConfigError as exc:
                    raise ConfigError(f"{wl}: {exc}") from None
                neutral.append(value(neutral_d, s, f"{w}: neutral", float))
                parked.append(value(parked_d.get(side, neutral_d), s, f"{w}: parked.{side}", float))
            for name, pose in (("neutral", neutral), ("parked", parked)):
                for j, q, l in zip(joints, pose, lims):
                    if not l.lower <= q <= l.upper:
                        raise ConfigError(f"{w}: {name} {j} = {q} is outside [{l.lower}, {l.upper}]")
            ga = value(a, "gripper", wa, dict)
            gj = tuple(value(ga, "joints", f"{wa}.gripper", list))
            m = value(ga, "mimic", f"{wa}.gripper", dict)
            mimic = Mimic(value(m, "joint", wa, str), value(m, "of", wa, str),
                          value(m, "multiplier", wa, float))
            if len(gj) != 2 or mimic.joint != gj[1] or mimic.of != gj[0]:
                raise ConfigError(f"{wa}.gripper: joints must be [driven, mimic] matching 'mimic'")
            gripper = GripperConfig(
                joints=gj, mimic=mimic,
                **{k: value(g, k, f"{w}: gripper", float) for k in
                   ("finger_travel", "stroke", "gap_closed", "gap_open", "force_limit",
                    "finger_friction", "tcp_offset")},
                fingers=FingerDimensions.from_dict(value(g, "fingers", f"{w}: gripper", dict, default={}),
                                                   f"{w}: gripper.fingers"))
            if not 0 < gripper.gap_closed < gripper.gap_open:
                raise ConfigError(f"{w}: gripper gap_closed must be positive and below gap_open")
            arms[side] = ArmConfig(side, joints, tuple(lims), tuple(neutral), tuple(parked),
                                   value(a, "tcp_link", wa, str), gripper)
        default_arm = value(d, "default_arm", w, str)
        if default_arm not in arms:
            raise ConfigError(f"{w}: default_arm {default_arm!r} is not one of {sorted(arms)}")
        return cls(name=value(d, "name", w, str), urdf_package=package, urdf_path=upath,
                   base_xyz=vector(base, "xyz", f"{w}: base_pose", 3),
                   base_rpy=vector(base, "rpy", f"{w}: base_pose", 3),
                   default_arm=default_arm, arms=arms, source=w)


# --------------------------------------------------------------------------------------
# Camera calibration
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of the colour stream (depth is aligned to colour).

    Pixels: ``u`` = column, ``v`` = row; ``fx, fy, cx, cy`` in pixels; depth range in metres.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    depth_min: float = 0.11
    depth_max: float = 3.0

    def __post_init__(self):
        if self.width <= 0 or self.height <= 0:
            raise ConfigError(f"intrinsics: image size must be positive, got {self.width}x{self.height}")
        if self.fx <= 0 or self.fy <= 0:
            raise ConfigError(f"intrinsics: focal lengths must be positive, got {self.fx}, {self.fy}")
        if not 0 < self.depth_min < self.depth_max:
            raise ConfigError(f"intrinsics: need 0 < depth_min < depth_max, got "
                              f"{self.depth_min}, {self.depth_max}")

    @property
    def K(self) -> np.ndarray:
        """3x3 camera matrix."""
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class DepthNoise:
    """D435-like depth noise (see ``twin.camera.DepthNoiseModel``)."""

    enabled: bool = True
    baseline: float = 0.050          # m, stereo baseline
    subpixel: float = 0.08           # px, disparity RMS error
    focal_px: float = 383.0          # px, focal length of the depth imager
    edge_dropout: float = 0.5        # probability that a pixel on a depth edge is invalid
    edge_threshold: float = 0.02     # m, depth jump that counts as an edge
    quantisation: float = 0.001      # m, depth unit (z16 at scale 1 mm)


def load_intrinsics(path: str | Path) -> tuple[Intrinsics, DepthNoise]:
    """Read ``calibration/<camera>.yaml``: intrinsics and the depth-noise parameters."""
    path = Path(path)
    d = load_yaml(path)
    w = str(path)
    i = value(d, "intrinsics", w, dict)
    wi = f"{w}: intrinsics"
    try:
        intr = Intrinsics(width=value(i, "width", wi, int), height=value(i, "height", wi, int),
                          fx=value(i, "fx", wi, float), fy=value(i, "fy", wi, float),
                          cx=value(i, "cx", wi, float), cy=value(i, "cy", wi, float),
                          depth_min=value(i, "depth_min", wi, float, 0.11),
                          depth_max=value(i, "depth_max", wi, float, 3.0))
    except ConfigError as exc:
        if str(exc).startswith(w):
            raise
        raise ConfigError(f"{w}: {exc}") from None
    n = value(d, "depth_noise", w, dict, default={})
    wn = f"{w}: depth_noise"
    fields = {f.name: f for f in dataclasses.fields(DepthNoise)}
    unknown = set(n) - set(fields)
    if unknown:
        raise ConfigError(f"{wn}: unknown keys {sorted(unknown)}")
    kwargs = {}
    for k, v in n.items():
        if k == "enabled":
            if not isinstance(v, bool):
                raise ConfigError(f"{wn}: 'enabled' must be true or false, got {v!r}")
            kwargs[k] = v
        else:
            kwargs[k] = value(n, k, wn, float)
            if kwargs[k] < 0:
                raise ConfigError(f"{wn}: {k!r} must be non-negative, got {v!r}")
    return intr, DepthNoise(**kwargs)


@dataclass(frozen=True)
class Extrinsics:
    """A rigid transform ``T_parent_child`` (4x4, metres) with its frame names."""

    parent: str
    child: str
    matrix: np.ndarray = field(repr=False)
    source: str = ""
    metadata: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        m = np.asarray(self.matrix, dtype=float)
        if m.shape != (4, 4) or not np.all(np.isfinite(m)):
            raise ConfigError(f"{self.source}: transform must be a finite 4x4 matrix")
        R = m[:3, :3]
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-5) or np.linalg.det(R) < 0:
            raise ConfigError(f"{self.source}: rotation of {self.parent}->{self.child} is not orthonormal")
        if not np.allclose(m[3], [0, 0, 0, 1]):
            raise ConfigError(f"{self.source}: last row of the transform must be [0, 0, 0, 1]")


def load_extrinsics(path: str | Path, parent: str = "base", child: str | None = None) -> Extrinsics:
    """Read a transform file (``calibration/*.yaml``) holding ``T_<parent>_<child>``.

    The file stores ``parent``, ``child``, ``translation`` (m) and ``rotation`` as a
    quaternion ``[x, y, z, w]``; optional metadata (method, date, residuals) is kept.

    Raises:
        ConfigError: missing keys, wrong frames, or a non-rigid transform.
    """
    from scipy.spatial.transform import Rotation

    path = Path(path)
    d = load_yaml(path)
    w = str(path)
    t = value(d, "transform", w, dict)
    wt = f"{w}: transform"
    p, c = value(t, "parent", wt, str), value(t, "child", wt, str)
    if p != parent or (child is not None and c != child):
        raise ConfigError(f"{w}: holds T_{p}_{c}, expected T_{parent}_{child or '<camera>'}")
    xyz = vector(t, "translation", wt, 3)
    q = np.array(vector(t, "quaternion_xyzw", wt, 4))
    if abs(np.linalg.norm(q) - 1.0) > 1e-3:
        raise ConfigError(f"{wt}: quaternion_xyzw must have unit norm, got norm {np.linalg.norm(q):.4f}")
    m = np.eye(4)
    m[:3, :3] = Rotation.from_quat(q / np.linalg.norm(q)).as_matrix()
    m[:3, 3] = xyz
    meta = {k: v for k, v in d.items() if k != "transform"}
    return Extrinsics(parent=p, child=c, matrix=m, source=w, metadata=meta)


def save_extrinsics(path: str | Path, ext: Extrinsics, **metadata) -> None:
    """Write ``ext`` in the format ``load_extrinsics`` reads, with extra metadata keys."""
    from scipy.spatial.transform import Rotation

    m = np.asarray(ext.matrix)
    q = Rotation.from_matrix(m[:3, :3]).as_quat()
    doc = {"transform": {"parent": ext.parent, "child": ext.child,
                         "translation": [float(v) for v in m[:3, 3]],
                         "quaternion_xyzw": [float(v) for v in q]}}
    doc.update(metadata)
    Path(path).write_text(yaml.safe_dump(doc, sort_keys=False))


# --------------------------------------------------------------------------------------
# Workspace and scene
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Workspace:
    """Axis-aligned box (m, base frame) the TCP must stay in."""

    min: tuple[float, float, float]
    max: tuple[float, float, float]

    def __post_init__(self):
        if not all(a < b for a, b in zip(self.min, self.max)):
            raise ConfigError(f"workspace: min {self.min} must be below max {self.max} on every axis")

    def contains(self, p: np.ndarray) -> bool:
        p = np.asarray(p, dtype=float)
        return bool(np.all(p >= np.asarray(self.min)) and np.all(p <= np.asarray(self.max)))

    @classmethod
    def from_dict(cls, d: dict, where: str = "workspace") -> "Workspace":
        if not isinstance(d, dict):
            raise ConfigError(f"{where}: needs 'min' and 'max', three numbers each, got {d!r}")
        return cls(vector(d, "min", where, 3), vector(d, "max", where, 3))


DEFAULT_WORKSPACE = Workspace(min=(0.25, -0.95, -0.172), max=(1.10, 0.95, 0.60))


@dataclass(frozen=True)
class SceneConfig:
    """The lab around the robot.  Metres, in the robot base frame unless stated.

    The table top (0.75 m above the floor, a common lab table) spans x in
    ``[table_x_min, table_x_max]``; objects are placed in the region
    ``x_range`` x ``y_range``, which the right arm reaches top-down and the torso camera sees.
    """

    table_height: float = 0.75                 # m above the floor
    table_x_min: float = 0.45
    table_x_max: float = 1.10
    table_y_half: float = 0.70
    object_x_range: tuple[float, float] = (0.58, 0.78)
    object_y_range: tuple[float, float] = (-0.34, -0.10)
    time_step: float = 1.0 / 200.0             # s; two physics steps per 100 Hz setpoint
    solver_iterations: int = 50
    table_friction: float = 0.6
    settle_time: float = 1.5                   # s, longest wait for objects to come to rest
    settle_speed: float = 5e-3                 # m/s and rad/s, "at rest" below this
    # The fingers' contact compliance (N/m; N s/m): None keeps PyBullet's rigid contact, on which
    # a finger landing on an object reads as a one-step spike of ~170 N, so a guarded move
    # (``driver.guard_force``) needs a value (a real finger pad gives ~0.7 mm under 20 N: 3e4).
    finger_stiffness: float | None = None
    finger_damping: float = 300.0
    # What a real table has besides the objects (``twin.sim.world.World.lay_out_distractors``):
    # on, every placement on an empty table first lays out up to ``max_distractors`` flat sheets
    # (paper, a mat, tape; at most 2.8 mm high together, below the executive's 3 mm "on an
    # object" height), a table-top texture made at run time and a random light, all drawn from
    # the placement's generator.  Off (the default) the twin is the plain table under a fixed light.
    distractors: bool = False
    max_distractors: int = 3                   # sheets per placement: 0 to this many, uniformly
    # With distractors on: the chance per placement that the table's near or right edge is moved
    # to 4-10 cm from the object region, so that it shows in the workspace crop (the floor beyond).
    table_edge_chance: float = 0.25
    # The arm that is not grasping (parked) and the head stand exactly still until something
    # commands them (``twin.sim.world.World.freeze_joints``): no motors of theirs in the solver,
    # which those ten joints otherwise make 40 % of a physics step.  False: their motors hold them,
    # sagging a little under their weight, as the grasping arm is held.
    freeze_parked: bool = True
    # In a twin that commands one arm (the trial's and the clutter rounds' stage: ``World``'s
    # ``one_arm``), the parked arm, its open gripper and the head welded where they are parked:
    # fixed joints in the loaded robot, so not degrees of freedom the solver goes over (a physics
    # step about 0.76 as long as with them frozen).  A command that would move them is refused,
    # naming this key.  The emulator, the mirror and the real robot's preview move both arms and
    # never weld.  False: they are frozen (``freeze_parked``) or held.
    weld_parked: bool = True
    # The robot's links on fixed joints (covers, sensor mounts, the hands' camera and range
    # finder) folded into the link they hang from (``twin.sim.merged_urdf``), the same masses,
    # inertias, shapes and frames: 56 links become 35, a physics step about 0.86 as long.
    # Kept apart: each hand from the wrist to the TCP, the finger tips, and the surfaces a refusal
    # names off the arms (torso, pedestal, the head's covers).  False: Baxter's URDF link by link.
    merge_fixed_links: bool = True
    # The driver's camera renders each frame the robot can change no pixel of (no pixel of it
    # in view, no shadow of it that the camera sees) in a copy of the scene without the robot
    # (``twin.sim.picture``): the same frame to the bit, in about 0.6 of the time (Baxter's
    # triangles were over a third of one).  False: every frame rendered with the robot in the scene.
    robotless_picture: bool = True

    @classmethod
    def from_dict(cls, d: dict, where: str = "scene") -> "SceneConfig":
        """Build from a mapping (e.g. the ``scene`` section of a setup YAML)."""
        known = set(cls.__dataclass_fields__)
        unknown = set(d) - known
        if unknown:
            raise ConfigError(f"{where}: unknown keys {sorted(unknown)}; known are {sorted(known)}")
        kwargs = {}
        for k, v in d.items():
            if k in ("object_x_range", "object_y_range"):
                lo, hi = vector(d, k, where, 2)
                if not lo < hi:
                    raise ConfigError(f"{where}: {k} must be [low, high] with low < high, got {v!r}")
                kwargs[k] = (lo, hi)
            elif k == "finger_stiffness" and v is None:
                kwargs[k] = None
            elif k == "solver_iterations":
                kwargs[k] = value(d, k, where, int)
                if kwargs[k] < 1:
                    raise ConfigError(f"{where}: solver_iterations must be >= 1, got {v!r}")
            elif k in ("distractors", "freeze_parked", "weld_parked", "merge_fixed_links", "robotless_picture"):
                kwargs[k] = value(d, k, where, bool)
            elif k == "max_distractors":
                kwargs[k] = value(d, k, where, int, lo=0, hi=10)
            elif k == "table_edge_chance":
                kwargs[k] = value(d, k, where, float, lo=0.0, hi=1.0)
            else:
                kwargs[k] = value(d, k, where, float)
                if kwargs[k] <= 0 and k != "table_x_min":
                    raise ConfigError(f"{where}: {k} must be a positive number, got {v!r}")
        return cls(**kwargs)


# --------------------------------------------------------------------------------------
# Setup: which driver and camera, with which calibration
# --------------------------------------------------------------------------------------
#: ``driver.speed_scale`` when a setup file leaves it out: the twin (``type: sim``) at full speed,
#: a real robot at 0.3 of its velocity limits.
SIM_SPEED_SCALE = 1.0
REAL_ROBOT_SPEED_SCALE = 0.3
#: ``executive.guard_force`` when a setup file leaves it out (N): the descent and the close stop as
#: soon as the contact force on the arm and gripper exceeds it.
DEFAULT_GUARD_FORCE = 15.0
#: ``executive.touch_retries`` when a setup file leaves it out.
DEFAULT_TOUCH_RETRIES = 3
#: ``executive.touch_force`` when a setup file leaves it out (N).
DEFAULT_TOUCH_FORCE = 4.0
#: The most ``touch_retries`` and ``second_tries`` a setup file may ask for.
MAX_TOUCH_RETRIES = 5
MAX_SECOND_TRIES = 3
#: ``executive.shake_amplitude`` (m) and ``shake_moves`` when a setup file leaves them out: the
#: data generator's shake (``twin.datagen.gripper.AttemptConfig``), whose labels the judge matches.
DEFAULT_SHAKE_AMPLITUDE = 0.02
DEFAULT_SHAKE_MOVES = 4
#: The most a setup file may ask of the shake: m (a larger value is more likely millimetres than a
#: shake), and moves.
MAX_SHAKE_AMPLITUDE = 0.05
MAX_SHAKE_MOVES = 8
#: Keys that moved from ``driver:`` to ``executive:``.
MOVED_TO_EXECUTIVE = ("guard_force", "touch_retries")


@dataclass(frozen=True)
class RecoverySettings:
    """Which of the executive's recoveries run (``twin.executive.recoveries``); each is
    switched in the setup file's ``executive.recoveries`` section."""

    touch_reaim: bool = True           # a finger's tip on the object's top: re-aimed by where it touched
    centring: bool = True              # both tips touched in turn: centred between the two edges
    side_push: bool = True             # a push from the side: moved along the push
    next_candidate: bool = True        # both fingers touched: the frame's next candidate
    look_again: bool = True            # the touches or the descent moved the object: a fresh frame
    turn_after_empty_close: bool = True   # the fingers closed on nothing, no tip touched: a fresh
                                       # frame, the grasp there turned a quarter


@dataclass(frozen=True)
class ExecutiveSettings:
    """The ``executive`` section of a setup file: the guards, the recoveries' budgets and the
    shake after the lift."""

    # N: guarded moves (the descent, the close) stop when the contact force on the arm and
    # gripper exceeds this; null turns the guards off.
    guard_force: float | None = DEFAULT_GUARD_FORCE
    # Re-aims per candidate after a descent stopped by a touch (0: reported blocked at once).
    touch_retries: int = DEFAULT_TOUCH_RETRIES
    # Candidates per attempt after the first (the frame's next one, or a fresh look's best).
    second_tries: int = 1
    # N: a descent that pushed this hard (below the guard) before an empty close moved the object.
    touch_force: float = DEFAULT_TOUCH_FORCE
    recoveries: RecoverySettings = field(default_factory=RecoverySettings)
    # m: after the lift the TCP moves this far sideways and back, along the gripper's y then x
    # axis, before the hold and the judge (as the data generator's labels were made).
    shake_amplitude: float = DEFAULT_SHAKE_AMPLITUDE
    # Sideways moves of the shake (0: no shake).
    shake_moves: int = DEFAULT_SHAKE_MOVES

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], where: str) -> "ExecutiveSettings":
        """Raises ``ConfigError`` naming ``where`` and the key."""
        known = {"guard_force", "touch_retries", "second_tries", "touch_force", "recoveries", "shake_amplitude",
                 "shake_moves"}
        unknown = set(d) - known
        if unknown:
            raise ConfigError(f"{where}: unknown keys {sorted(unknown)}; known are {sorted(known)}")
        guard = value(d, "guard_force", where, float, default=DEFAULT_GUARD_FORCE, none_ok=True)
        if guard is not None and guard <= 0:
            raise ConfigError(f"{where}: guard_force must be a positive force (N) or null, got {guard}")
        counts = {}
        for key, default, most in (("touch_retries", DEFAULT_TOUCH_RETRIES, MAX_TOUCH_RETRIES),
                                   ("second_tries", 1, MAX_SECOND_TRIES),
                                   ("shake_moves", DEFAULT_SHAKE_MOVES, MAX_SHAKE_MOVES)):
            n = value(d, key, where, default=default)
            if isinstance(n, bool) or not isinstance(n, int) or not 0 <= n <= most:
                raise ConfigError(f"{where}: {key} must be a whole number from 0 to {most}, got {n!r}")
            counts[key] = n
        touch = value(d, "touch_force", where, float, default=DEFAULT_TOUCH_FORCE)
        if touch <= 0:
            raise ConfigError(f"{where}: touch_force must be a positive force (N), got {touch}")
        shake = value(d, "shake_amplitude", where, float, default=DEFAULT_SHAKE_AMPLITUDE)
        if not 0 < shake <= MAX_SHAKE_AMPLITUDE:
            raise ConfigError(f"{where}: shake_amplitude must be a length in m above 0 and at most "
                              f"{MAX_SHAKE_AMPLITUDE:g}, got {shake:g} (shake_moves 0 turns the shake off)")
        rd = value(d, "recoveries", where, dict, default={}, none_ok=True) or {}
        names = [f.name for f in dataclasses.fields(RecoverySettings)]
        bad = set(rd) - set(names)
        if bad:
            raise ConfigError(f"{where}: recoveries: unknown {sorted(bad)}; known are {names}")
        for k, v in rd.items():
            if not isinstance(v, bool):
                raise ConfigError(f"{where}: recoveries.{k} must be true or false, got {v!r}")
        return cls(guard, counts["touch_retries"], counts["second_tries"], touch, RecoverySettings(**rd),
                   shake_amplitude=shake, shake_moves=counts["shake_moves"])


@dataclass(frozen=True)
class DriverSettings:
    """The ``driver`` section of a setup file.  ``type`` picks the implementation
    (``twin.drivers.DRIVERS``); ``options`` are that implementation's own settings."""

    type: str
    arm: str = "right"
    speed_scale: float = 1.0          # fraction of the velocity limits (a setup file's default:
                                      # SIM_SPEED_SCALE or REAL_ROBOT_SPEED_SCALE)
    rate_hz: float = 100.0            # how often a held position is re-sent (trajectories
                                      # stream at their own 100 Hz)
    options: Mapping[str, Any] = field(default_factory=dict)
    # Real robots only: run every trajectory in the twin first (``twin.sim.preview``), with
    # these keyword arguments of ``TwinPreview``.  The twin itself needs no preview.
    preview: bool = True
    preview_options: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class CameraSettings:
    """The ``camera`` section: ``type`` (``sim`` or ``realsense``), calibration files."""

    type: str
    intrinsics: Path
    extrinsics: Path
    noise: bool = True                # twin only: D435 depth noise on
    options: Mapping[str, Any] = field(default_factory=dict)
    # Twin only: the mount the simulated camera renders from, when ``extrinsics`` is a
    # calibration of it (e.g. a hand-eye result); default: ``extrinsics`` itself.
    true_extrinsics: Path | None = None
    # The camera's housing at its mount is a collision body the arms avoid (the twin's world and
    # the real robot's preview); false: a camera that is not on the robot (a tripod, measured only
    # in the twin).
    housing: bool = True


@dataclass(frozen=True)
class SetupConfig:
    """A whole setup (``configs/sim.yaml``, ``configs/real.yaml``): robot, driver, camera,
    workspace and, for the twin, the scene.  Paths inside are relative to the file."""

    robot: RobotConfig
    driver: DriverSettings
    camera: CameraSettings
    workspace: Workspace
    scene: SceneConfig                # the twin's lab (the preview and mirror use it too)
    source: str = ""
    raw: Mapping[str, Any] = field(default_factory=dict)
    executive: ExecutiveSettings = field(default_factory=ExecutiveSettings)   # guards, recoveries
    #: how much of Baxter as it is the twin plays (``twin.fidelity``; the ``fidelity`` section)
    fidelity: Fidelity = field(default_factory=Fidelity.baxter)

    def intrinsics(self) -> tuple[Intrinsics, DepthNoise]:
        intr, noise = load_intrinsics(self.camera.intrinsics)
        if not self.camera.noise:
            noise = dataclasses.replace(noise, enabled=False)
        return intr, noise

    def extrinsics(self) -> Extrinsics:
        return load_extrinsics(self.camera.extrinsics, parent="base")

    def true_extrinsics(self) -> Extrinsics:
        """Twin only: where the simulated camera really is (``camera.true_extrinsics``, default
        ``camera.extrinsics``).  The executive always uses ``extrinsics()``."""
        return load_extrinsics(self.camera.true_extrinsics or self.camera.extrinsics, parent="base")

    @classmethod
    def from_yaml(cls, path: str | Path | None = None) -> "SetupConfig":
        """Parse a setup file (default ``configs/sim.yaml``).

        Raises:
            ConfigError: naming the file and the offending key.
        """
        path = Path(path) if path else paths.CONFIGS_DIR / "sim.yaml"
        d = load_yaml(path)
        w = str(path)
        known = {"robot", "driver", "camera", "workspace", "scene", "executive", "fidelity"}
        unknown = set(d) - known
        if unknown:
            raise ConfigError(f"{w}: unknown sections {sorted(unknown)}; known are {sorted(known)}")

        def rel(p):
            p = Path(p)
            return p if p.is_absolute() else (path.parent / p).resolve()

        robot = RobotConfig.from_yaml(rel(value(d, "robot", w, str)) if "robot" in d else None)
        dd = value(d, "driver", w, dict)
        wd = f"{w}: driver"
        dtype = value(dd, "type", wd, str)
        arm = value(dd, "arm", wd, str, default=robot.default_arm)
        if arm not in robot.arms:
            raise ConfigError(f"{wd}: arm {arm!r} is not one of {sorted(robot.arms)}")
        speed = value(dd, "speed_scale", wd, float,
                     default=SIM_SPEED_SCALE if dtype == "sim" else REAL_ROBOT_SPEED_SCALE)
        if not 0 < speed <= 1:
            raise ConfigError(f"{wd}: speed_scale must be in (0, 1], got {speed}")
        rate = value(dd, "rate_hz", wd, float, default=100.0)
        if not 5 < rate <= 1000:
            raise ConfigError(f"{wd}: rate_hz must be in (5, 1000] (Baxter times out below 5 Hz), got {rate}")
        moved = [k for k in MOVED_TO_EXECUTIVE if k in dd]
        if moved:
            raise ConfigError(f"{wd}: {', '.join(moved)} moved to the executive section: write "
                              + ", ".join(f"executive.{k}" for k in moved) + " instead of "
                              + ", ".join(f"driver.{k}" for k in moved))
        common = ("type", "arm", "speed_scale", "rate_hz")
        if dtype != "sim":          # the twin is its own preview: there these keys are unknown options
            common += ("preview", "preview_options")
        preview = value(dd, "preview", wd, bool, default=dtype != "sim")
        preview_options = value(dd, "preview_options", wd, dict, default={}, none_ok=True) or {}
        opts = {k: v for k, v in dd.items() if k not in common}
        driver = DriverSettings(dtype, arm, speed, rate, opts, preview and dtype != "sim", preview_options)
        executive = ExecutiveSettings.from_dict(value(d, "executive", w, dict, default={}, none_ok=True) or {},
                                                f"{w}: executive")
        cd = value(d, "camera", w, dict)
        wc = f"{w}: camera"
        noise = value(cd, "noise", wc, default=True)
        if not isinstance(noise, bool):
            raise ConfigError(f"{wc}: 'noise' must be true or false, got {noise!r}")
        true_ext = value(cd, "true_extrinsics", wc, str, default=None)
        housing = value(cd, "housing", wc, default=True)
        if not isinstance(housing, bool):
            raise ConfigError(f"{wc}: 'housing' must be true or false, got {housing!r}")
        camera = CameraSettings(type=value(cd, "type", wc, str, default="sim"),
                                intrinsics=rel(value(cd, "intrinsics", wc, str)),
                                extrinsics=rel(value(cd, "extrinsics", wc, str)), noise=noise,
                                options={k: v for k, v in cd.items()
                                         if k not in ("type", "intrinsics", "extrinsics", "noise",
                                                      "true_extrinsics", "housing")},
                                true_extrinsics=rel(true_ext) if true_ext is not None else None,
                                housing=housing)
        for f in (camera.intrinsics, camera.extrinsics) + ((camera.true_extrinsics,) if true_ext else ()):
            if not f.is_file():
                raise ConfigError(f"{wc}: calibration file {f} not found")
        ws = Workspace.from_dict(d["workspace"], f"{w}: workspace") if "workspace" in d else DEFAULT_WORKSPACE
        scene = SceneConfig.from_dict(value(d, "scene", w, dict, default={}), f"{w}: scene")
        try:
            fidelity = Fidelity.from_setting(d.get("fidelity"), f"{w}: fidelity")
        except FidelityError as exc:
            raise ConfigError(str(exc)) from None
        return cls(robot=robot, driver=driver, camera=camera, workspace=ws, scene=scene, source=w, raw=d,
                   executive=executive, fidelity=fidelity)
