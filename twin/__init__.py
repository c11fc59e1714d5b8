"""Baxter grasping twin: a PyBullet digital twin of a Rethink Baxter with a RealSense D435,
and the Sparse-GRConvNet / Sparse-GINNet grasp networks (Edge-PopUp) that drive it.

Layers, lowest first, ranked 0 to 6; a module imports only from its own layer or below, and
PyBullet only in the kinematics and the simulation (tests/test_layers.py, which ranks every module):

Core (rank 0; pure: no scene, no robot, no network, no PyBullet):
    config          typed robot / camera / setup configuration from YAML
    validation      the one checker of values read from users' files
    paths           where the repository's data and installed packages are
    machine         what this machine's CPU is and offers (its model, its flags)
    transforms      rigid transforms named by their frames
    camera          D435 camera model: frames, project / deproject, depth noise
    grasp           grasp rectangles and the rectangle metric
    grasp_geometry  image grasp <-> table grasp (depth, intrinsics, extrinsics)
    finger_clearance  do the open fingers come down clear? (depth image, gripper geometry); a touch re-aims
    safety          the one validation every robot command passes
    trajectory      ruckig jerk-limited trajectories
    outcomes        how an attempt ends (Outcome) and what the arm touched (Contact)
    objects         object sets (``objects/*.yaml``)
    watchdog        stops the arm when setpoints stop arriving
    fidelity        Baxter as it is: the wrench, gripper, arm, contact and camera models; the force guard
    shapes          procedural objects made from a number (extrusions, plates, superquadrics, handles, rims)
    cluster         the parallel work of the data and trial commands: this machine's processes or Ray

Kinematics (rank 1; PyBullet on clients of their own, no scene: they serve the real robot too):
    bullet          PyBullet clients (quiet URDF loads); pybullet's errors turned into the callers' own
    ik              forward kinematics and iterated PyBullet IK at Cartesian waypoints
    hulls           convex hulls of a body's links' visual shapes (a link that draws no pixel)
    selfmask        the robot's own pixels in a frame, rendered from its joints and the camera pose

Perception and learning (rank 2):
    perception      crop, preprocessing, robot removal, grasp support, decoding, the grasp detector
    nets            GR-ConvNet, GI-NNet and their Edge-PopUp sparse versions, checkpoints
    datasets        Cornell, Jacquard and twin-generated data

Robot (rank 3):
    drivers         the driver interface, its composition (the twin's driver reached by name only),
                    the real Baxter and cameras
    ros             Baxter's ROS 1 interface from Python 3 (message types, rospy)

Simulation (rank 4):
    sim             the PyBullet scene, simulated camera and driver, trial staging, clutter scenes,
                    preview, mirror
    datagen         the twin's own grasp dataset generator (scenes and a floating gripper in PyBullet)

Executive (rank 5):
    executive       one grasp attempt: perceive, plan, execute, judge, recover
                    (records: what an attempt saw and did; planner: candidate filters and motion
                    planning; motions; recoveries: the strategies and their loop; judges; settings)

Command lines (rank 6; thin: parse, build, run; ``calibration`` and ``experiments`` too):
    trial           python -m twin.trial       grasp trials (one object, or clutter removal) with a report
    train           python -m twin.train       training (the Trainer)
    evaluate        python -m twin.evaluate    rectangle-metric accuracy
    bench           python -m twin.bench       network speed on this machine
    scene           python -m twin.scene       look at the twin
    mirror          python -m twin.mirror      the twin follows the real robot
    emulate         python -m twin.emulate     the twin as a Baxter on a ROS master
    faults          python -m twin.faults      fault-injection report (twin and over ROS)
    touchoff        python -m twin.touchoff    measure the real table's height with the robot
    wrenchcheck     python -m twin.wrenchcheck check the endpoint wrench's noise, frame and sign by hand
    mounts          python -m twin.mounts      the trial over a spread of camera mounts
"""

__version__ = "0.1.0"
