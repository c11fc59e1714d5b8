"""Baxter grasping twin: a PyBullet digital twin of a Rethink Baxter with a RealSense D435,
and the Sparse-GRConvNet / Sparse-GINNet grasp networks (Edge-PopUp) that drive it.

Pipeline stages, one module each:
    config       typed robot / camera / driver configuration from YAML
    objects      object sets (``objects/*.yaml``)
    world        the PyBullet scene (owns its physics client)
    camera       D435 camera model: render, noise, project / deproject
    transforms   rigid transforms named by their frames
    safety       the one validation function every robot command passes
    drivers      the driver interface and its simulated / real implementations
    nets         GR-ConvNet, GI-NNet and their Edge-PopUp sparse versions
    grasp        grasp rectangles and the rectangle metric
    decode       network maps <-> grasps
    datasets     Cornell, Jacquard and twin-generated data
    train / evaluate / bench   training, evaluation and benchmarks
    ik / trajectory / executive / trial   the grasp executive and the trial runner
"""

__version__ = "0.1.0"
