"""Shared fixtures: the twin is expensive to build (~1.5 s to load the Baxter URDF), so tests
share one per module where they do not change it irreversibly."""
from pathlib import Path

import numpy as np
import pytest

from twin.config import RobotConfig, SetupConfig

from rosmaster import ros_master  # noqa: F401 - the real ROS master fixture, for every test module

SHARED_DATASETS = Path(__file__).resolve().parents[1].parent / "shared" / "datasets"


@pytest.fixture(scope="session")
def robot_config() -> RobotConfig:
    return RobotConfig.from_yaml()


@pytest.fixture(scope="session")
def setup_config() -> SetupConfig:
    return SetupConfig.from_yaml()


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(1234)
