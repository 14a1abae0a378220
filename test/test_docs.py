"""Every command and code snippet in the README and docs/ runs as written, so they cannot rot again.

Each shell command (fenced ``bash`` blocks, and inline commands of ``spherical-joint-sim`` or
``python tools/...``) and each fenced ``python`` block is classified by the table below:

* ``run``: executed as written, in a scratch directory holding the checkout's ``config/`` (the
  commands are written from the repository root), with ``spherical-joint-sim`` and ``python`` the
  current interpreter's; exit status 0 is required.
* ``help``: too long to run in a test (a bench, a sweep of 200 runs): its subcommand or tool must
  exist and every ``--option`` it uses must appear in that command's ``--help``.
* ``skip``: cannot run on this machine or needs another process; the reason names what tests it instead.

A command no row matches fails the test: a new command in the docs must be classified here.
"""
from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md"] + sorted((ROOT / "docs").glob("*.md"))

#: (pattern on the command as written, action, reason or note) — first match wins
CLASSES = [
    (r"^bash tools/setup\.sh && \.venv/bin/python -m pytest", "skip", "the test suite itself (.ci/run runs it)"),
    (r"^\.venv/bin/python -m pytest", "skip", "the test suite itself"),
    (r"^(bash tools/setup\.sh && )?(\.venv/bin/)?spherical-joint-sim simulate ", "run", ""),
    (r"^spherical-joint-sim warmup$", "run", ""),
    (r"^spherical-joint-sim patterns run\.mcap", "run", "after the simulate above wrote run.mcap"),
    (r"^spherical-joint-sim (analyze|patterns|sweep|bench|warmup) ", "help", ""),
    (r"^spherical-joint-sim (node|replay)\b", "skip", "starts a ROS node: test_package.py::test_cli_node_subcommand_passes_ros_args, test_replay.py"),
    (r"^python -c 'from spherical_joint_sim\.core\.parameters import parameter_table_markdown", "run", ""),
    (r"^python tools/(bench_\w+|profile_\w+|paper_study|stick_convergence)\.py", "help", ""),
    (r"^(ros2|colcon) ", "skip", "ros2cli, rosbag2 and colcon's ROS build are not installable here; "
                                 "test_package.py tests the contract they use"),
    (r"^<prefix>/lib/spherical_joint_sim/node", "skip", "test_package.py runs the installed executable"),
    (r"^source \.venv/bin/activate$", "skip",
     "test_readme_says_to_activate_the_venv_and_it_serves_the_commands runs the commands in it"),
]

#: fenced python blocks: (their first code line, action, reason)
SNIPPETS = [
    ("import numpy as np", "run", ""),
    ("from spherical_joint_sim.core.scene import Scene", "run", ""),
    ("import rclpy", "skip", "a parameter client of a running node: test_node.py sets parameters the same way"),
]


def _blocks(lang: str):
    for path in DOCS:
        for m in re.finditer(r"^( *)```(\w*)\n(.*?)^\1```", path.read_text(), re.S | re.M):
            if m.group(2) == lang:
                yield path, "\n".join(line[len(m.group(1)):] for line in m.group(3).splitlines())


def shell_commands() -> list[tuple[str, str]]:
    found = []
    for path, body in _blocks("bash"):
        for line in body.splitlines():
            line = line.split("  #")[0].strip()
            if line and not line.startswith("#"):
                found.append((path.name, line))
    inline = re.compile(r"`((?:spherical-joint-sim (?:simulate|analyze|patterns|sweep|bench|warmup|node|replay)"
                        r"|python tools/|python -c )[^`]*)`")
    for path in DOCS:
        for m in inline.finditer(path.read_text()):
            for part in re.split(r"; (?=python |spherical-joint-sim )", m.group(1)):
                found.append((path.name, " ".join(part.split())))     # inline code may wrap lines
    return found


def classify(command: str):
    """(action, reason); a synopsis (``[--option]``, ``a|b``, ``...``) or a bare subcommand name is
    checked against its ``--help`` rather than run."""
    synopsis = " [" in command or "|" in command or "..." in command
    if re.fullmatch(r"spherical-joint-sim \w+", command) and command != "spherical-joint-sim warmup":
        return "help", "the subcommand named in prose exists"
    for pattern, action, reason in CLASSES:
        if re.search(pattern, command):
            return ("help" if synopsis and action == "run" else action), reason
    return None, None


def test_every_documented_command_is_classified():
    unknown = [f"{doc}: {cmd}" for doc, cmd in shell_commands() if classify(cmd)[0] is None]
    assert not unknown, "classify these commands in test_docs.CLASSES:\n" + "\n".join(unknown)
    for path, body in _blocks("python"):
        first = next(line for line in body.splitlines() if line.strip())
        assert any(first == s for s, _, _ in SNIPPETS), f"{path.name}: classify the snippet {first!r}"


@pytest.fixture(scope="module")
def scratch(tmp_path_factory):
    """A directory laid out like the repository root for what the docs run: config/ beside them."""
    d = tmp_path_factory.mktemp("docs")
    shutil.copytree(ROOT / "config", d / "config")
    return d


def _argv(command: str) -> list[str]:
    import shlex
    command = re.sub(r"^bash tools/setup\.sh && ", "", command)
    words = shlex.split(command)
    if words[0] in ("spherical-joint-sim", ".venv/bin/spherical-joint-sim"):
        return [sys.executable, "-m", "spherical_joint_sim", *words[1:]]
    if words[0] in ("python", ".venv/bin/python", "python3"):
        return [sys.executable, *words[1:]]
    return words


def _runnable():
    cmds = [(doc, c) for doc, c in shell_commands() if classify(c)[0] == "run"]
    # patterns reads the recording a simulate of the same docs wrote: run the writers first
    return sorted(set(cmds), key=lambda dc: "patterns" in dc[1])


@pytest.mark.slow
@pytest.mark.parametrize("doc, command", _runnable(), ids=[c[:60] for _, c in _runnable()])
def test_documented_command_runs(doc, command, scratch, subprocess_env):
    if "patterns run.mcap" in command and not (scratch / "run.mcap").exists():
        subprocess.run(_argv("spherical-joint-sim simulate --params config/truss_cell.yaml --duration 0.2 "
                             "--set node.rate=20000 --out run.mcap"), cwd=scratch, env=subprocess_env,
                       check=True, capture_output=True, timeout=300)
    proc = subprocess.run(_argv(command), cwd=scratch, env=subprocess_env, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, f"{doc}: {command}\n{proc.stderr[-2000:]}"


def _help_target(command: str) -> list[str]:
    argv = _argv(command)
    if argv[1] == "-m":                                   # spherical-joint-sim SUBCOMMAND
        return argv[:4] + ["--help"]
    return argv[:2] + ["--help"]                          # python tools/X.py


@pytest.mark.slow
@pytest.mark.parametrize("doc, command", sorted({(d, c) for d, c in shell_commands() if classify(c)[0] == "help"}),
                         ids=lambda v: v[:60] if isinstance(v, str) else None)
def test_documented_long_command_has_its_options(doc, command, subprocess_env):
    proc = subprocess.run(_help_target(command), cwd=ROOT, env=subprocess_env, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, f"{doc}: {command}: --help failed\n{proc.stderr[-1000:]}"
    for option in set(re.findall(r"(?<![\w-])(--[a-z][\w-]*)", command)):
        assert option in proc.stdout, f"{doc}: {command}: {option} is not an option ({_help_target(command)})"


@pytest.mark.slow
@pytest.mark.parametrize("doc, snippet", [(p.name, b) for p, b in _blocks("python")],
                         ids=lambda v: v.splitlines()[0][:40] if "\n" in str(v) else v)
def test_documented_python_runs(doc, snippet, scratch, subprocess_env):
    first = next(line for line in snippet.splitlines() if line.strip())
    action, reason = next((a, r) for s, a, r in SNIPPETS if s == first)
    if action == "skip":
        pytest.skip(reason)
    proc = subprocess.run([sys.executable, "-c", snippet], cwd=scratch, env=subprocess_env, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, f"{doc}: snippet failed\n{snippet}\n{proc.stderr[-2000:]}"


def test_setup_says_what_it_does_and_hides_the_editable_install_box(tmp_path):
    """tools/setup.sh on a fresh checkout: a line before pip's silent minute and before the compile,
    pip's editable install with setuptools' 'Editable installation' warning filtered, and at the end
    how to activate the venv. Run with a stand-in .venv/bin/python that records its calls."""
    (tmp_path / "tools").mkdir()
    shutil.copy(ROOT / "tools" / "setup.sh", tmp_path / "tools" / "setup.sh")
    shutil.copy(ROOT / "setup.py", tmp_path / "setup.py")
    bin_ = tmp_path / ".venv" / "bin"
    bin_.mkdir(parents=True)
    log = tmp_path / "calls.log"
    (bin_ / "python").write_text(f'#!/usr/bin/env bash\necho "$PYTHONWARNINGS|$*" >> {log}\necho "[python $*]"\n')
    (bin_ / "python").chmod(0o755)
    proc = subprocess.run(["bash", "tools/setup.sh"], cwd=tmp_path, capture_output=True, text=True, timeout=60,
                          env={"PATH": "/usr/bin:/bin", "HOME": str(tmp_path)})
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout.splitlines()
    first_pip = next(i for i, line in enumerate(out) if line.startswith("[python -m pip"))
    assert any("installing" in line and "pip" in line for line in out[:first_pip])
    warmup = out.index("[python -m spherical_joint_sim warmup]")
    assert "compiling" in out[warmup - 1] and "source .venv/bin/activate" in out[-1]
    editable = [c for c in log.read_text().splitlines() if "install -q -e" in c]
    assert editable and editable[0].startswith("ignore:Editable installation|")
    again = subprocess.run(["bash", "tools/setup.sh"], cwd=tmp_path, capture_output=True, text=True, timeout=60,
                           env={"PATH": "/usr/bin:/bin", "HOME": str(tmp_path)})
    assert "[python -m pip" not in again.stdout                       # installed: the stamp says so


def test_readme_says_to_activate_the_venv_and_it_serves_the_commands():
    """The README tells to activate the venv before its commands; in the activated venv the console
    script and the interpreter with numba are the ones found on PATH."""
    readme = (ROOT / "README.md").read_text()
    assert "source .venv/bin/activate" in readme
    if not (ROOT / ".venv" / "bin" / "activate").exists():
        pytest.skip("no .venv here (tools/setup.sh makes it)")
    proc = subprocess.run(["bash", "-c", "source .venv/bin/activate && command -v spherical-joint-sim && "
                           "python -c 'import numba, spherical_joint_sim'"], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().endswith("/bin/spherical-joint-sim")
