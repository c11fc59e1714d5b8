"""Grasp attempts staged and judged in the twin: each attempt places its object anew and the
judge reads the object's true pose."""
from __future__ import annotations

import numpy as np

from twin.config import SetupConfig
from twin.objects import ObjectSpec
from twin.sim.world import World


def attempt_rng(seed: int, object_index: int, trial: int) -> np.random.Generator:
    """The generator of one attempt: independent of the order attempts run in."""
    return np.random.default_rng(np.random.SeedSequence([seed, object_index, trial]))


class TwinJudge:
    """Success in the twin: the object rose at least ``min_lift`` (m) above its rest height and
    both fingers touch it, after the hold."""

    def __init__(self, world: World, name: str, min_lift: float = 0.10):
        self.world, self.name, self.min_lift = world, name, min_lift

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
        self.world = World(setup.robot, setup.scene, gui=gui, rng=np.random.default_rng(seed))

    def prepare(self, spec: ObjectSpec, object_index: int, trial: int) -> TwinJudge:
        """Place ``spec`` for attempt ``trial`` of object number ``object_index``; its judge."""
        self.world.remove_objects()
        rng = attempt_rng(self.seed, object_index, trial)
        self.world.rng = rng
        self.world.place_objects([spec], rng)
        return TwinJudge(self.world, spec.name)

    def close(self) -> None:
        self.world.close()
