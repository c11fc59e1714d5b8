"""Install the Baxter grasping twin: ``pip install torch==2.13.0 -e ".[test]"``.

The sparse inference kernel (``twin/nets/_kernels/spconv.c``, AVX2 + FMA, OpenMP) is built here;
where it cannot be (no C compiler, no OpenMP), the install goes on without it and sparse models
run on the dense kernels (``twin.nets.sparse_kernel`` says so once at run time).
"""
import sys

from setuptools import Extension, find_packages, setup
from setuptools.command.build_ext import build_ext


class OptionalBuildExt(build_ext):
    """Build the C kernels if this machine can; never fail the install because of them."""

    def run(self):
        try:
            super().run()
        except Exception as exc:  # noqa: BLE001 - the kernel is an optimisation, not a requirement
            self._warn(exc)

    def build_extension(self, ext):
        try:
            super().build_extension(ext)
        except Exception as exc:  # noqa: BLE001
            self._warn(exc)

    @staticmethod
    def _warn(exc):
        print(f"WARNING: the sparse inference kernel was not built ({type(exc).__name__}: {exc}); "
              "sparse models will run on the dense kernels", file=sys.stderr)


SPARSE_KERNEL = Extension(
    "twin.nets._kernels._spconv", ["twin/nets/_kernels/spconv.c"],
    extra_compile_args=["-O3", "-mavx2", "-mfma", "-fopenmp", "-std=c99"], extra_link_args=["-fopenmp"])

setup(
    name="baxter-grasp-twin",
    version="0.1.0",
    description=(
        "PyBullet digital twin of a Rethink Baxter with a RealSense D435 for grasping "
        "with Sparse-GRConvNet / Sparse-GINNet (Edge-PopUp)"
    ),
    python_requires=">=3.10",
    ext_modules=[SPARSE_KERNEL],
    cmdclass={"build_ext": OptionalBuildExt},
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
        "test": ["pytest>=7", "pytest-xdist>=3"],
        "realsense": ["pyrealsense2>=2.54"],
        # --ray on the data and sweep commands (twin.cluster, docs/cluster.md); "default" brings
        # the cluster launcher (ray up) and the dashboard.
        "cluster": ["ray[default]>=2.9"],
        # No "ros" extra: ROS 1 (rospy, genpy, std/sensor/geometry_msgs) is not on PyPI. Install it
        # from Debian/Ubuntu packages, ROS Noetic or RoboStack (docs/real_robot.md); the Baxter
        # driver generates Baxter's own message types at run time.
    },
)
