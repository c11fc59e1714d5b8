"""A URDF with its fixed-joint links folded into their parents, for a faster physics step.

PyBullet's Featherstone solver visits every link of a multibody at every step, a link on a fixed
joint as much as a moving one: Baxter's URDF has 56 links, 37 of them on fixed joints (the
torso, the pedestal, sensor and cover links, the hands' mounts), and each costs the solver time
while moving as one body with its parent.  ``merge_fixed_links`` writes the same robot with
those links folded into the link they hang from: their visual and collision shapes moved into the
parent's frame, their masses and inertias added to the parent's (about the combined centre of
mass, by the parallel axis theorem), the joints below them attached to the parent at the
composed origin.  The robot's dynamics are those of the original (a rigid body is a rigid body
whichever link holds it); PyBullet's own ``URDF_MERGE_FIXED_LINKS`` is not used: it misplaces
the merged masses (``tests/test_merged_urdf.py``: the gravity torque at ``right_s1`` 44.7 against
the URDF's 49.7 N m with every joint at 0.3 rad).

Links named in ``keep`` stay links of their own (a frame the code reads, a contact surface it
tells apart), as do the links below a movable joint.  ``MergedURDF.frames`` says, for each folded
link, the link that now carries it and its pose there.

``weld_joints`` writes the same robot with some movable joints made fixed where they stand (the
trial's parked arm and head, ``twin.sim.world.World.welded``): the same links, in the same
order, at the same frames, and fewer degrees of freedom for the solver.
"""
from __future__ import annotations

import hashlib
import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from twin import paths
from twin import transforms as tf


@dataclass(frozen=True)
class MergedURDF:
    """A merged URDF written to ``path``.

    Attributes:
        path: the merged file (its meshes named by absolute path: it loads from anywhere).
        source: the URDF it was made from.
        frames: folded link name -> (the link that carries it, ``T_carrier_link`` 4x4).
        drawn: the folded links that have a visual shape.
    """

    path: Path
    source: Path
    frames: dict[str, tuple[str, np.ndarray]]
    drawn: frozenset = frozenset()

    def carrier(self, link: str) -> str:
        """The link of the merged robot that carries ``link`` (``link`` itself if it was kept)."""
        return self.frames[link][0] if link in self.frames else link

    def offset(self, link: str) -> np.ndarray:
        """``T_carrier_link``: identity for a kept link."""
        return self.frames[link][1] if link in self.frames else np.eye(4)


#: Changes with what ``merge_fixed_links`` writes: a file written by another version is not reused.
_FORMAT = 1


def _origin(el) -> np.ndarray:
    o = el.find("origin") if el is not None else None
    if o is None:
        return np.eye(4)
    xyz = [float(v) for v in o.get("xyz", "0 0 0").split()]
    rpy = [float(v) for v in o.get("rpy", "0 0 0").split()]
    return tf.from_xyz_rpy(xyz, rpy)


def _set_origin(el, T: np.ndarray) -> None:
    o = el.find("origin")
    if o is None:
        o = ET.Element("origin")
        el.insert(0, o)
    with warnings.catch_warnings():     # gimbal lock: still the same rotation, checked below
        warnings.simplefilter("ignore", UserWarning)
        rpy = Rotation.from_matrix(T[:3, :3]).as_euler("xyz")
    xyz = T[:3, 3]
    if not np.allclose(tf.from_xyz_rpy(xyz, rpy)[:3, :3], T[:3, :3], atol=1e-9):
        raise ValueError(f"a composed joint origin has no roll-pitch-yaw: {T[:3, :3]}")
    o.set("xyz", " ".join(repr(float(v)) for v in xyz))
    o.set("rpy", " ".join(repr(float(v)) for v in rpy))


def _inertial(link) -> tuple[float, np.ndarray, np.ndarray] | None:
    """(mass, COM in the link frame, inertia about the COM in the link frame) or None."""
    el = link.find("inertial")
    if el is None:
        return None
    m = float(el.find("mass").get("value"))
    T = _origin(el)
    i = el.find("inertia")
    g = {k: float(i.get(k, 0.0)) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
    I = np.array([[g["ixx"], g["ixy"], g["ixz"]], [g["ixy"], g["iyy"], g["iyz"]], [g["ixz"], g["iyz"], g["izz"]]])
    R = T[:3, :3]
    return m, T[:3, 3].copy(), R @ I @ R.T


def combine_inertials(parts) -> tuple[float, np.ndarray, np.ndarray]:
    """Parts (mass, COM, inertia about that COM), all in one frame -> their sum (mass, COM,
    inertia about the combined COM), by the parallel axis theorem."""
    m = sum(p[0] for p in parts)
    if m <= 0:
        return 0.0, np.zeros(3), np.zeros((3, 3))
    c = sum(p[0] * p[1] for p in parts) / m
    I = np.zeros((3, 3))
    for mi, ci, Ii in parts:
        d = ci - c
        I += Ii + mi * (d @ d * np.eye(3) - np.outer(d, d))
    return m, c, I


def _write_inertial(link, mass: float, com: np.ndarray, I: np.ndarray) -> None:
    old = link.find("inertial")
    if old is not None:
        link.remove(old)
    el = ET.Element("inertial")
    ET.SubElement(el, "origin", xyz=" ".join(repr(float(v)) for v in com), rpy="0 0 0")
    ET.SubElement(el, "mass", value=repr(float(mass)))
    ET.SubElement(el, "inertia", ixx=repr(float(I[0, 0])), ixy=repr(float(I[0, 1])), ixz=repr(float(I[0, 2])),
                  iyy=repr(float(I[1, 1])), iyz=repr(float(I[1, 2])), izz=repr(float(I[2, 2])))
    link.insert(0, el)


def fixed_ancestors(root: ET.Element, link: str) -> list[str]:
    """``link`` and the links above it up to (not including) the first one on a movable joint or
    the root, nearest first, in a parsed URDF (``root``, its ``<robot>`` element): the links a
    fixed chain holds rigidly to ``link``'s moving body."""
    parent_joint = {j.find("child").get("link"): j for j in root.findall("joint")}
    if link not in {l.get("name") for l in root.findall("link")}:
        raise ValueError(f"URDF {root.get('name')!r}: no link named {link!r}")
    out = [link]
    j = parent_joint.get(link)
    while j is not None and j.get("type") == "fixed":
        up = j.find("parent").get("link")
        j = parent_joint.get(up)
        if j is None or j.get("type") != "fixed":
            break                   # ``up`` is the moving body itself (or the root): it stays anyway
        out.append(up)
    return out


def _resolve_mesh(ref: str, source: Path) -> str:
    """A mesh reference of ``source`` as an absolute path: ``package://P/rest`` is looked for as
    ``P/rest`` in the source's folder and each folder above it (as PyBullet does), a relative path
    beside the source."""
    if ref.startswith("package://"):
        rest = ref[len("package://"):]
        for folder in [source.parent, *source.parents]:
            if (folder / rest).is_file():
                return str(folder / rest)
        raise FileNotFoundError(f"{source}: mesh {ref} not found in its folder or any above it")
    p = Path(ref)
    return str(p if p.is_absolute() else (source.parent / p).resolve())


def merge_fixed_links(source: str | Path, keep=(), out_dir: str | Path | None = None) -> MergedURDF:
    """Fold every link on a fixed joint into its parent, except those named in ``keep`` (and
    the root).  Written once per source (its place and content) and ``keep`` under ``out_dir``
    (default: a folder of this user's in the system's temporary folder), and reused."""
    source = Path(source)
    text = source.read_bytes()
    keep = frozenset(keep)
    # The file names the source's meshes by absolute path: its place is part of what it is.
    digest = hashlib.sha1(b"%d\0" % _FORMAT + str(source.resolve()).encode() + b"\0" + text + b"\0"
                          + "\0".join(sorted(keep)).encode()).hexdigest()[:16]
    root = ET.fromstring(text)
    links = {l.get("name"): l for l in root.findall("link")}
    joints = root.findall("joint")
    parent_joint = {j.find("child").get("link"): j for j in joints}
    missing = sorted(keep - set(links))
    if missing:
        raise ValueError(f"{source}: merge_fixed_links: no link named {missing}")

    # Each link's carrier and its pose there, walking down from the root.
    frames: dict[str, tuple[str, np.ndarray]] = {}

    def carrier(name: str) -> tuple[str, np.ndarray]:
        if name in frames:
            return frames[name]
        j = parent_joint.get(name)
        if j is None or j.get("type") != "fixed" or name in keep:
            frames[name] = (name, np.eye(4))
        else:
            up, T_up = carrier(j.find("parent").get("link"))
            frames[name] = (up, T_up @ _origin(j))
        return frames[name]

    for name in links:
        carrier(name)
    folded = {n: f for n, f in frames.items() if f[0] != n}

    # Inertials, visuals and collisions into the carriers.
    parts: dict[str, list] = {}
    for name, link in links.items():
        c, T = frames[name]
        inert = _inertial(link)
        if inert is not None:
            m, com, I = inert
            parts.setdefault(c, []).append((m, T[:3, :3] @ com + T[:3, 3], T[:3, :3] @ I @ T[:3, :3].T))
    for name, (c, T) in folded.items():
        for tag in ("visual", "collision"):
            for el in links[name].findall(tag):
                _set_origin(el, T @ _origin(el))
                links[c].append(el)
    for c in {f[0] for f in folded.values()}:
        if c in parts:
            _write_inertial(links[c], *combine_inertials(parts[c]))

    # The joints below a folded link hang from its carrier; the folded links and their joints go.
    for j in joints:
        child = j.find("child").get("link")
        if child in folded:
            root.remove(j)
            continue
        p = j.find("parent").get("link")
        if p in folded:
            c, T = folded[p]
            j.find("parent").set("link", c)
            _set_origin(j, T @ _origin(j))
    for name in folded:
        root.remove(links[name])
    # Meshes by absolute path: the merged file lies elsewhere than the source.
    for m in root.iter("mesh"):
        m.set("filename", _resolve_mesh(m.get("filename", ""), source))
    # ROS-only elements that name folded links (transmissions, gazebo tags) mean nothing here.
    for el in list(root):
        if el.tag in ("gazebo", "transmission"):
            root.remove(el)

    out_dir = paths.user_temp_dir("merged_urdf") if out_dir is None else Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{source.stem}.merged-{digest}.urdf"
    if not path.is_file():
        paths.write_whole(path, lambda f: ET.ElementTree(root).write(f, encoding="utf-8", xml_declaration=True))
    return MergedURDF(path=path, source=source, frames={n: (c, T.copy()) for n, (c, T) in folded.items()},
                      drawn=frozenset(n for n in folded if links[n].find("visual") is not None))


_WELD_FORMAT = 1


def weld_joints(source: str | Path, positions: dict[str, float], out_dir: str | Path | None = None) -> Path:
    """The URDF ``source`` with the named movable joints made fixed at ``positions`` (joint name
    -> rad, or m for a prismatic joint): each joint's origin composed with its motion there, its
    limits, axis and dynamics dropped.  The links keep their names, shapes and order: the loaded
    robot's link and joint indices are the source's, and the welded joints are no degrees of
    freedom in the solver.  Written once per source (place and content) and positions under
    ``out_dir`` (default: a folder of this user's in the system's temporary folder), and reused.

    Raises:
        ValueError: a named joint is not in the file, or is not revolute, continuous or prismatic.
    """
    source = Path(source)
    text = source.read_bytes()
    weld = {n: float(q) for n, q in positions.items()}
    digest = hashlib.sha1(b"%d\0" % _WELD_FORMAT + str(source.resolve()).encode() + b"\0" + text + b"\0"
                          + repr(sorted(weld.items())).encode()).hexdigest()[:16]
    root = ET.fromstring(text)
    joints = {j.get("name"): j for j in root.findall("joint")}
    missing = sorted(set(weld) - set(joints))
    if missing:
        raise ValueError(f"{source}: weld_joints: no joint named {missing}")
    for name, q in weld.items():
        j = joints[name]
        kind = j.get("type")
        if kind not in ("revolute", "continuous", "prismatic"):
            raise ValueError(f"{source}: weld_joints: joint {name!r} is {kind}, not revolute, continuous or prismatic")
        a = j.find("axis")
        axis = [float(v) for v in (a.get("xyz") if a is not None else "1 0 0").split()]
        _set_origin(j, _origin(j) @ tf.joint_motion(axis, q, kind == "prismatic")[0])
        j.set("type", "fixed")
        for tag in ("axis", "limit", "dynamics", "mimic", "safety_controller", "calibration"):
            for el in j.findall(tag):
                j.remove(el)
    # A joint that mimics a welded one would follow nothing.
    for j in joints.values():
        m = j.find("mimic")
        if m is not None and m.get("joint") in weld:
            raise ValueError(f"{source}: weld_joints: joint {j.get('name')!r} mimics the welded "
                             f"{m.get('joint')!r}; weld it too")
    for m in root.iter("mesh"):
        m.set("filename", _resolve_mesh(m.get("filename", ""), source))
    out_dir = paths.user_temp_dir("welded_urdf") if out_dir is None else Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{source.stem}.welded-{digest}.urdf"
    if not path.is_file():
        paths.write_whole(path, lambda f: ET.ElementTree(root).write(f, encoding="utf-8", xml_declaration=True))
    return path
