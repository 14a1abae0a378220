"""The ament_python package: ``colcon build`` in a temporary workspace, then the contract
``ros2 run spherical_joint_sim node`` relies on (ament index -> prefix -> lib/<pkg>/node)."""
from __future__ import annotations

import ast
import importlib.util
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

PACKAGE = "spherical_joint_sim"
IGNORE = shutil.ignore_patterns(".git", ".venv", "__pycache__", "*.pyc", ".pytest_cache", "build", "install",
                                "log", "*.mcap", "*.egg-info")


@pytest.fixture(scope="module")
def workspace(repo_root, tmp_path_factory) -> Path:
    """A colcon workspace with a copy of this checkout in src/, built offline."""
    ws = tmp_path_factory.mktemp("ws")
    shutil.copytree(repo_root, ws / "src" / PACKAGE, ignore=IGNORE)
    env = {k: v for k, v in os.environ.items() if not k.startswith(("AMENT_", "COLCON_"))}
    env["COLCON_HOME"] = str(ws / ".colcon")             # no user defaults/mixins
    cmd = [sys.executable, "-m", "colcon", "--log-base", str(ws / "log"), "build",
           "--base-paths", str(ws / "src"), "--build-base", str(ws / "build"),
           "--install-base", str(ws / "install")]
    result = subprocess.run(cmd, cwd=ws, env=env, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, f"colcon build failed:\n{result.stdout}\n{result.stderr}"
    return ws


def _prefix(workspace: Path, monkeypatch) -> Path:
    """What ``ros2 run`` does first: the package prefix from the ament index on AMENT_PREFIX_PATH."""
    from ament_index_python.packages import get_package_prefix
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(workspace / "install" / PACKAGE))
    return Path(get_package_prefix(PACKAGE))


@pytest.mark.slow
@pytest.mark.ros
def test_colcon_build_installs_marker_share_and_executable(workspace, monkeypatch):
    install = workspace / "install" / PACKAGE
    assert (install / "share" / "ament_index" / "resource_index" / "packages" / PACKAGE).is_file()
    assert (install / "share" / PACKAGE / "package.xml").is_file()
    assert (install / "share" / PACKAGE / "config" / "truss_cell.yaml").is_file()
    assert _prefix(workspace, monkeypatch) == install
    for name in ("node", "replay", "spherical-joint-sim"):
        exe = install / "lib" / PACKAGE / name
        assert exe.is_file() and os.access(exe, os.X_OK), f"lib/{PACKAGE}/{name} is not an executable file"


@pytest.mark.slow
@pytest.mark.ros
def test_ros2_run_contract_publishes_and_stops_on_sigint(workspace, monkeypatch, subprocess_env):
    """Start lib/<pkg>/node from the index prefix with the installed params file (the installed
    package only: the checkout is not on PYTHONPATH), see it publish, SIGINT, exit 0."""
    rclpy = pytest.importorskip("rclpy")
    from geometry_msgs.msg import WrenchStamped

    from spherical_joint_sim.interface import topics as T
    from spherical_joint_sim.ros.qos import rclpy_qos as qos_profile

    prefix = _prefix(workspace, monkeypatch)
    site = next((prefix / "lib").glob("python3*/site-packages"))
    # lib/<pkg>/node runs `python3` from PATH, as ros2 run does on a ROS machine (the interpreter
    # with rclpy: /usr/bin/python3 after sourcing ROS, or an activated venv's)
    path = os.pathsep.join([str(Path(sys.executable).parent), subprocess_env.get("PATH", "")])
    env = dict(subprocess_env, AMENT_PREFIX_PATH=str(prefix), PYTHONPATH=str(site), PATH=path)
    params = prefix / "share" / PACKAGE / "config" / "truss_cell.yaml"
    proc = subprocess.Popen([str(prefix / "lib" / PACKAGE / "node"), "--ros-args", "--params-file", str(params),
                             "-p", "node.realtime:=false"], env=env, cwd=workspace,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("package_probe", context=ctx)
    got = []
    node.create_subscription(WrenchStamped, T.WRENCH, got.append, qos_profile(T.TOPICS[T.WRENCH].qos))
    executor = rclpy.executors.SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    try:
        end = time.monotonic() + 240   # a fresh install compiles the numba kernels on first start (~35 s)
        while len(got) < 20 and time.monotonic() < end and proc.poll() is None:
            executor.spin_once(timeout_sec=0.05)
        running = proc.poll() is None
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=15)
    finally:
        if proc.poll() is None:
            proc.kill()
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    assert running, f"the node exited early:\n{out}"
    assert len(got) >= 20, f"received {len(got)} wrench messages:\n{out}"
    assert all(m.header.frame_id == "socket" for m in got)
    assert proc.returncode == 0, out


def _ros_imports(package_dir: Path) -> set[str]:
    """Top-level modules imported by the package that are ROS packages (rclpy or with msg/srv)."""
    names = set()
    for path in package_dir.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])

    def is_ros(name):
        if name == "rclpy":
            return True
        try:
            return any(importlib.util.find_spec(f"{name}.{sub}") for sub in ("msg", "srv"))
        except (ImportError, ValueError):
            return False
    return {n for n in names if is_ros(n)}


def test_package_xml_format3_ament_python_and_exec_depends(repo_root):
    from catkin_pkg.package import parse_package
    pkg = parse_package(str(repo_root / "package.xml"))
    assert pkg.package_format == 3 and pkg.name == PACKAGE
    assert pkg.get_build_type() == "ament_python"
    exec_depends = {d.name for d in pkg.exec_depends}
    needed = _ros_imports(repo_root / PACKAGE)
    assert {"rclpy", "geometry_msgs", "diagnostic_msgs", "rosgraph_msgs", "std_srvs"} <= needed
    assert needed <= exec_depends, f"imported but not exec_depend: {sorted(needed - exec_depends)}"
    assert (repo_root / "resource" / PACKAGE).is_file()
    cfg = (repo_root / "setup.cfg").read_text()
    assert f"install_scripts=$base/lib/{PACKAGE}" in cfg and f"script_dir=$base/lib/{PACKAGE}" in cfg


@pytest.mark.slow
def test_pip_install_puts_only_the_cli_on_path(repo_root, tmp_path):
    """A wheel of the package (what pip installs): one console script, ``spherical-joint-sim``; no
    ``node``/``replay`` on PATH (``node`` would shadow Node.js); the ROS executables are data files
    under ``lib/spherical_joint_sim`` (executable), where ``ros2 run`` looks."""
    import configparser
    import stat
    import zipfile
    src = tmp_path / "src"
    shutil.copytree(repo_root, src, ignore=IGNORE)
    result = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                             "--no-index", "-q", "-w", str(tmp_path / "dist"), str(src)],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    wheel = next((tmp_path / "dist").glob(f"{PACKAGE}-*.whl"))
    with zipfile.ZipFile(wheel) as zf:
        names = zf.namelist()
        entry_points = next(n for n in names if n.endswith(".dist-info/entry_points.txt"))
        config = configparser.ConfigParser()
        config.read_string(zf.read(entry_points).decode())
        assert sorted(config["console_scripts"]) == ["spherical-joint-sim"]
        assert not [n for n in names if ".data/scripts/" in n], "scripts would land on PATH"
        for exe in ("node", "replay"):
            name = next(n for n in names if n.endswith(f".data/data/lib/{PACKAGE}/{exe}"))
            mode = zf.getinfo(name).external_attr >> 16
            assert mode & stat.S_IXUSR, f"lib/{PACKAGE}/{exe} is not executable in the wheel"
            assert zf.read(name).startswith(b"#!/usr/bin/env python3\n")


@pytest.mark.slow
@pytest.mark.ros
def test_cli_node_subcommand_passes_ros_args(python, subprocess_env, default_params_file):
    """``spherical-joint-sim node --ros-args ...`` is the node: a misspelt parameter is refused with
    its suggestion (exit 2), the words after ``node`` reach rcl untouched."""
    result = subprocess.run([python, "-m", PACKAGE, "node", "--ros-args", "--params-file",
                             str(default_params_file), "-p", "joint.clearence:=1e-3"],
                            env=subprocess_env, capture_output=True, text=True, timeout=120)
    out = result.stdout + result.stderr
    assert result.returncode == 2, out
    assert "joint.clearence" in out and "did you mean 'joint.clearance'" in out and "Traceback" not in out
    help_text = subprocess.run([python, "-m", PACKAGE, "node", "-h"], env=subprocess_env,
                               capture_output=True, text=True, timeout=60)
    assert help_text.returncode == 0 and "--ros-args" in help_text.stdout


def test_version_is_written_once_and_package_xml_repeats_it(repo_root):
    """setup.py reads the package's __version__; package.xml (which ROS reads statically) must agree."""
    import re
    import spherical_joint_sim
    xml = (repo_root / "package.xml").read_text()
    assert re.search(r"<version>([^<]+)</version>", xml).group(1) == spherical_joint_sim.__version__
    assert "VERSION = re.search" in (repo_root / "setup.py").read_text()
