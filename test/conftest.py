"""Test-wide settings: DDS stays on loopback, on a domain of this test run's own."""

from __future__ import annotations

import os

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(100 + os.getpid() % 100))
os.environ.setdefault("MPLBACKEND", "Agg")

import pytest

# Tests that start DDS nodes, servers or whole processes; the rest are pure and take seconds
# (`make test-fast` runs those).
SLOW_MODULES = {"test_colcon", "test_executables", "test_faults", "test_tune"}


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "ros: starts ROS 2 nodes (DDS on loopback)")
    config.addinivalue_line("markers", "slow: builds, servers or several processes")


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        module = item.module
        if module is None:
            continue
        if "rclpy" in vars(module) or "ros_session" in vars(module) or hasattr(module, "ControllerNode"):
            item.add_marker(pytest.mark.ros)
        if module.__name__.rsplit(".", 1)[-1] in SLOW_MODULES:
            item.add_marker(pytest.mark.slow)
