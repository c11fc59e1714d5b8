"""The simulation layer: the PyBullet twin of the lab and everything that runs on it (its physics
clients come from ``twin.bullet``, which the kinematics use as well).

    world     the scene: floor, table, Baxter, objects
    merged_urdf  the robot's fixed-joint links folded into their parents (a faster physics step)
    camera    the D435 rendered by PyBullet
    driver    the simulated Baxter behind the driver interface
    stage     trial attempts staged and judged in the twin
    clutter   packed and piled scenes for clutter-removal trials
    preview   real-robot trajectories checked in the twin first
    mirror    the twin following the real robot's joints
    viewer    what ``python -m twin.scene`` shows
"""
