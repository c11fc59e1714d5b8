"""Grasp attempts staged and judged in the twin: each attempt places its object anew and the
judge reads the object's true pose; a clutter round lays out several objects at once and the
judge names whichever one came up.  A judge's PyBullet failure comes out as ``DriverError``, as
the twin driver's do."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twin import bullet
from twin.config import SetupConfig
from twin.drivers.base import DriverError
from twin.objects import ObjectSpec
from twin.outcomes import AttemptRecord, Outcome
from twin.sim import clutter
from twin.sim.world import World


def attempt_rng(seed: int, object_index: int, trial: int) -> np.random.Generator:
    """The generator of one attempt: independent of the order attempts run in."""
    return np.random.default_rng(np.random.SeedSequence([seed, object_index, trial]))


class TwinJudge:
    """Success in the twin: the object rose at least ``min_lift`` (m) above its rest height and
    both fingers touch it, after the shake and the hold (the executive asks only where the
    gripper still held after the lift)."""

    def __init__(self, world: World, name: str, min_lift: float = 0.10):
        self.world, self.name, self.min_lift = world, name, min_lift

    @bullet.errors_as(DriverError)
    def verify(self, driver, arm: str) -> tuple[bool, str]:
        o = self.world.objects[self.name]
        rise = float(self.world.object_pose(self.name)[2, 3] - o.rest_z)
        held = driver.held_object(arm) == self.name
        ok = rise >= self.min_lift and held
        return ok, f"object {rise * 100:.1f} cm above rest, {'between' if held else 'not between'} the fingers"


class TwinStage:
    """The twin is the scene: every attempt clears the table and places its one object at a
    pose drawn from ``attempt_rng(seed, object, trial)``, which the camera's noise then draws
    from too, so a resumed run places and sees the same way.

    Args:
        setup: robot and scene.
        seed: the trial's seed.
        gui: show the twin in the PyBullet GUI.
    """

    def __init__(self, setup: SetupConfig, seed: int, gui: bool = False):
        self.seed = seed
        self.world = World(setup.robot, setup.scene, gui=gui, rng=np.random.default_rng(seed), one_arm=setup.driver.arm)

    def prepare(self, spec: ObjectSpec, object_index: int, trial: int) -> TwinJudge:
        """Place ``spec`` for attempt ``trial`` of object number ``object_index``; its judge."""
        self.world.remove_objects()
        rng = attempt_rng(self.seed, object_index, trial)
        self.world.rng = rng
        self.world.place_objects([spec], rng)
        return TwinJudge(self.world, spec.name)

    def close(self) -> None:
        self.world.close()


# --------------------------------------------------------------------------------------
# Clutter: rounds of several objects at once
# --------------------------------------------------------------------------------------
#: m, a clutter attempt that lifts nothing but moves another object more than this disturbed it.
DISTURB_DISTANCE = 0.02

#: The outcomes a clutter attempt that moved another object (and lifted nothing) turns into
#: ``disturbed``: the fingers reached the scene and came back empty.  A collision or an error
#: keeps its own code.
DISTURBABLE = (Outcome.NO_CONTACT, Outcome.SLIPPED, Outcome.BLOCKED)


def round_rng(seed: int, round_index: int) -> np.random.Generator:
    """The generator of one clutter round (its objects, their layout, the camera's noise):
    independent of the rounds run before it."""
    return np.random.default_rng(np.random.SeedSequence([seed, round_index]))


@dataclass
class AttemptEffect:
    """What one clutter attempt did to the scene."""

    target: str | None       # the object the grasp went for: the one between the fingers at the
                             # hold, else the one that lay nearest the grasp point; None: no grasp
                             # was chosen (or, on the real robot, none was named)
    held: list[str]          # the objects it lifted (one: a success; more: ``multiple_objects``)
    removed: list[str]       # the objects that left the table during it (carried or knocked off)


class ClutterJudge:
    """Success in a cluttered scene: exactly one object rose at least ``min_lift`` (m) above where
    it lay when the attempt began, and it is between the fingers, after the shake and the hold.
    Made at the start of an attempt: it keeps every object's position then."""

    def __init__(self, world: World, min_lift: float = 0.10):
        self.world, self.min_lift = world, min_lift
        self.start = {n: world.object_pose(n)[:3, 3].copy() for n in world.objects}
        self.lifted: list[str] = []          # set by ``verify``
        self.between: str | None = None      # set by ``verify``

    @bullet.errors_as(DriverError)
    def verify(self, driver, arm: str) -> tuple[bool, str]:
        w = self.world
        self.lifted = [n for n, p in self.start.items() if w.object_pose(n)[2, 3] - p[2] >= self.min_lift]
        self.between = driver.held_object(arm)
        ok = self.lifted == [self.between]
        fingers = f"{self.between} between the fingers" if self.between else "nothing between the fingers"
        lifted = ", ".join(self.lifted) if self.lifted else "nothing"
        return ok, f"lifted {lifted} ({self.min_lift * 100:g} cm or more), {fingers}"

    def moved(self) -> dict[str, float]:
        """Objects now more than ``DISTURB_DISTANCE`` from where they lay at the start, and how
        far (m)."""
        now = {n: float(np.linalg.norm(self.world.object_pose(n)[:3, 3] - p)) for n, p in self.start.items()}
        return {n: d for n, d in now.items() if d > DISTURB_DISTANCE}

    def target(self, result: AttemptRecord) -> str | None:
        """The object the attempt went for (``AttemptEffect.target``)."""
        if self.between is not None:
            return self.between
        if result.grasp_base is None:
            return None
        g = np.array([result.grasp_base.x, result.grasp_base.y])
        return min(self.start, key=lambda n: float(np.linalg.norm(self.start[n][:2] - g)))


class ClutterStage:
    """The twin lays out each clutter round (``twin.sim.clutter``: packed or a pile) from the
    round's generator, judges each attempt with a ``ClutterJudge``, and takes out of the world
    every object that ends up off the table (dropped off, or knocked off), so that it does not
    lie in view.

    Args:
        setup: robot and scene.
        scene: ``twin.sim.clutter.SCENES``.
        gui: show the twin in the PyBullet GUI.
    """

    def __init__(self, setup: SetupConfig, scene: str, gui: bool = False):
        self.build = clutter.BUILDERS[scene]
        self.world = World(setup.robot, setup.scene, gui=gui, one_arm=setup.driver.arm)

    def prepare_round(self, specs: list[ObjectSpec], rng: np.random.Generator) -> list[str]:
        """Clear the table and lay out ``specs`` from ``rng`` (which the camera's noise then draws
        from too); the names of those placed (any that fell off the table while settling are
        taken out of the world, and are not)."""
        self.world.remove_objects()
        self.world.rng = rng
        placed = [o.name for o in self.build(self.world, specs, rng)]
        for n in [n for n in placed if clutter.off_table(self.world, n)]:     # fell off while settling
            clutter.remove_object(self.world, n)
        return [n for n in placed if n in self.world.objects]

    def judge(self) -> ClutterJudge:
        """The judge of the next attempt (made before it starts)."""
        return ClutterJudge(self.world)

    def conclude(self, judge: ClutterJudge, result: AttemptRecord) -> AttemptEffect:
        """After an attempt: its outcome made ``multiple_objects`` when two or more objects came
        up, ``disturbed`` when nothing came up but another object moved (``DISTURBABLE``); the
        objects off the table removed from the world.  What it did."""
        target = judge.target(result)
        if len(judge.lifted) > 1:
            result.outcome = Outcome.MULTIPLE_OBJECTS
        elif not judge.lifted and result.outcome in DISTURBABLE:
            moved = {n: d for n, d in judge.moved().items() if n != target}
            if moved:
                result.outcome = Outcome.DISTURBED
                result.message += "; moved " + ", ".join(f"{n} {d * 100:.1f} cm" for n, d in moved.items())
        held = list(judge.lifted) if result.outcome in (Outcome.SUCCESS, Outcome.MULTIPLE_OBJECTS) else []
        removed = [n for n in self.world.objects if clutter.off_table(self.world, n)]
        for n in removed:
            clutter.remove_object(self.world, n)
        return AttemptEffect(target, held, removed)

    def on_table(self) -> list[str]:
        """The objects still on the table."""
        return list(self.world.objects)

    def close(self) -> None:
        self.world.close()
