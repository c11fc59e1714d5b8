"""Install the Baxter grasping twin: ``pip install torch==2.13.0 -e ".[test]"``."""
from setuptools import find_packages, setup

setup(
    name="baxter-grasp-twin",
    version="0.1.0",
    description=(
        "PyBullet digital twin of a Rethink Baxter with a RealSense D435 for grasping "
        "with Sparse-GRConvNet / Sparse-GINNet (Edge-PopUp)"
    ),
    python_requires=">=3.10",
    packages=find_packages(include=["twin", "twin.*", "calibration", "calibration.*",
                                    "experiments", "experiments.*"]),
    install_requires=[
        "pybullet>=3.2.5",
        # A range that the CPU wheel torch==2.13.0 satisfies.
        "torch>=2.1,<2.14",
        "opencv-python-headless>=4.8",
        "numpy>=1.24",
        "ruckig>=0.12",
        "scipy>=1.10",
        "pyyaml>=6.0",
        "example-robot-data>=4.1",
        "matplotlib>=3.7",
        "tqdm>=4.60",
    ],
    extras_require={
        "test": ["pytest>=7"],
        "realsense": ["pyrealsense2>=2.54"],
    },
)
