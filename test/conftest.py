"""Test-wide set-up: DDS stays on this machine, each test run gets its own ROS domain."""
from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]

# One domain per pytest process, in 0..101 (the IDs ROS 2 recommends on Linux: higher ones collide
# with the ephemeral port range), never traffic off this machine.
os.environ.setdefault("ROS_DOMAIN_ID", str(os.getpid() % 102))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.pop("ROS_STATIC_PEERS", None)



def test_cache_root(environ) -> str:
    """The tests' kernel cache: SPHERICAL_JOINT_SIM_TEST_CACHE_DIR, else a directory of its own under the
    user's XDG_CACHE_HOME when that is set, else in the temporary directory; never the user's own
    cache. Shared by the test runs of the same sources on this machine (the cache is keyed on them), so
    the inner loop does not compile every time; child processes inherit it."""
    if environ.get("SPHERICAL_JOINT_SIM_TEST_CACHE_DIR"):
        return environ["SPHERICAL_JOINT_SIM_TEST_CACHE_DIR"]
    return os.path.join(environ.get("XDG_CACHE_HOME") or tempfile.gettempdir(), "spherical_joint_sim-tests")


test_cache_root.__test__ = False          # a helper, not a test
os.environ["SPHERICAL_JOINT_SIM_CACHE_DIR"] = test_cache_root(os.environ)


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return REPO_ROOT


@pytest.fixture(scope="session")
def default_params_file() -> Path:
    return REPO_ROOT / "config" / "truss_cell.yaml"


@pytest.fixture
def subprocess_env() -> dict:
    """Environment for child processes: this checkout importable, same ROS domain, loopback only."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO_ROOT)] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    env["PYTHONUNBUFFERED"] = "1"
    return env


@pytest.fixture(scope="session")
def python() -> str:
    return sys.executable


#: Files whose every test starts or talks to ROS 2 nodes (rclpy and DDS on this machine).
ROS_FILES = ("test_node.py", "test_replay.py")


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.path.name in ROS_FILES:
            item.add_marker(pytest.mark.ros)
