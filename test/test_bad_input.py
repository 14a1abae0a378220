"""Bad input to the command line: one line on stderr naming what is wrong, exit 2, no traceback (and
a file the run got to write stays readable). Table-driven: each row is a parameters-file body or a
command-line change, and the words the message must contain."""
from __future__ import annotations

import os

import pytest

from spherical_joint_sim.cli import main

GOOD = """spherical_joint_sim:
  ros__parameters:
    joint:
      clearance: 1.0e-3
"""


def _params(body: str) -> str:
    return "spherical_joint_sim:\n  ros__parameters:\n" + "".join(f"    {line}\n" for line in body.splitlines())


BOMB = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
    f"{c}: &{c} [*{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}]\n" for p, c in zip("abcdefgh", "bcdefghi"))

#: (id, parameters file body or bytes, extra command-line words, words the message must contain)
FILE_CASES = [
    ("empty file", "", [], ["ros__parameters"]),
    ("no section", "other_node:\n  ros__parameters: {}\n", [], ["ros__parameters", "other_node"]),
    ("section not a map", "spherical_joint_sim:\n  ros__parameters: [1, 2]\n", [], ["not a map"]),
    ("top-level list", "- 1\n- 2\n", [], ["ros__parameters"]),
    ("yaml syntax", "spherical_joint_sim:\n  ros__parameters:\n    joint: {clearance: [1\n", [], ["not valid YAML"]),
    ("alias bomb", BOMB, [], ["aliases"]),
    ("random bytes", bytes(range(256)) * 4, [], ["UTF-8"]),
    ("invalid utf-8", b"spherical_joint_sim:\n  ros__parameters:\n    a: \xff\xfe\n", [], ["UTF-8"]),
    ("too large", "# " + "x" * (1 << 20) + "\n", [], ["larger than"]),
    ("unknown name", _params("joint:\n  clearence: 1.0e-3"), [], ["joint.clearence"]),
    ("string for float", _params("joint:\n  clearance: wide"), [], ["joint.clearance", "number"]),
    ("bool for float", _params("ball:\n  mass: true"), [], ["ball.mass"]),
    ("negative clearance", _params("joint:\n  clearance: -1.0e-3"), [], ["joint.clearance", "out of range"]),
    ("nan stiffness", _params("joint:\n  contact_stiffness: .nan"), [], ["joint.contact_stiffness", "finite"]),
    ("zero mass", _params("ball:\n  mass: 0.0"), [], ["ball.mass", "out of range"]),
    ("vector length", _params("ball:\n  initial_velocity: [1.0, 2.0]"), [], ["ball.initial_velocity", "3 components"]),
    ("huge initial velocity", _params("ball:\n  initial_velocity: [1.0e300, 0.0, 0.0]"), [],
     ["ball.initial_velocity", "out of range"]),
    ("huge socket spin", _params("socket:\n  angular_velocity: [0.0, 0.0, 1.0e300]"), [],
     ["socket.angular_velocity", "out of range"]),
    ("huge initial position", _params("ball:\n  initial_position: [2.0, 0.0, 0.0]"), [],
     ["ball.initial_position", "out of range"]),
    ("direction not unit", _params("excitation:\n  direction: [1.0, 1.0, 0.0]"), [], ["excitation.direction", "unit"]),
    ("planar with z", _params("model:\n  dimension: planar"), [], ["excitation.direction", "planar"]),
    ("bad choice", _params("model:\n  friction: sticky"), [], ["model.friction", "'coulomb'"]),
    ("bad method", _params("solver:\n  method: rk4"), [], ["solver.method", "'dop853'"]),
    ("mixed list", _params("excitation:\n  arma_ar: [1.5, x]"), [], ["excitation.arma_ar", "list of numbers"]),
    ("arma not stationary", _params("excitation:\n  source: arma\n  arma_ar: [1.5]"), [],
     ["excitation.arma_ar", "not stationary"]),
    ("arma order", _params("excitation:\n  arma_ar: [" + ", ".join(["0.0"] * 5000) + "]"), [],
     ["excitation.arma_ar", "at most 100"]),
    ("seed negative", _params("excitation:\n  seed: -1"), [], ["excitation.seed", "out of range"]),
    ("rate zero", _params("node:\n  rate: 0.0"), [], ["node.rate", "out of range"]),
    ("exact coulomb, fixed step", _params("joint:\n  friction_regularization: 0.0\nsolver:\n  method: paper_euler"),
     [], ["joint.friction_regularization", "paper_euler"]),
    ("printed law unregularised", _params("model:\n  friction: paper\njoint:\n  friction_regularization: 0.0"),
     [], ["joint.friction_regularization", "paper"]),
    ("repeated group", _params("joint:\n  clearance: 2.0e-3\njoint:\n  ball_radius: 0.02"), [],
     ["'joint'", "twice", "line 5"]),
    ("repeated name", _params("joint:\n  clearance: 2.0e-3\n  clearance: 1.0e-3"), [], ["'clearance'", "twice"]),
    ("deep flow nesting", "a: " + "[" * 3000 + "]" * 3000 + "\n", [], ["nested deeper than"]),
    ("deep block nesting", "".join(" " * i + f"k{i}:\n" for i in range(200)), [], ["nested deeper than"]),
    ("400-digit integer", _params("joint:\n  clearance: " + "9" * 400), [], ["joint.clearance", "400 digits"]),
    ("400-digit integer in a vector", _params("ball:\n  initial_velocity: [" + "9" * 400 + ", 0, 0]"), [],
     ["ball.initial_velocity", "400 digits"]),
    ("5000-digit integer", _params("excitation:\n  seed: " + "9" * 5000), [], ["digits"]),
    ("huge MA coefficient", _params("excitation:\n  source: arma\n  arma_ma: [1.0e300]"), [],
     ["excitation.arma_ma", "float range"]),
    ("integers and floats in a list", _params("excitation:\n  direction: [0, 0.6, 0.8]"), [],
     ["excitation.direction", "mixes integers and floats", "[0.0, 0.6, 0.8]"]),
    ("section of another node only", "/other_node:\n  ros__parameters:\n    joint: {clearance: 2.0e-3}\n", [],
     ["no 'spherical_joint_sim: ros__parameters:'", "'/other_node'"]),
]

#: (id, how the parameters file is given: a special file, words the message must contain)
SPECIAL_FILE_CASES = [
    ("a FIFO", "fifo", ["FIFO", "not a regular file"]),
    ("a device that never ends", "/dev/zero", ["/dev/zero", "character device"]),
    ("standard input", "/dev/stdin", ["/dev/stdin", "not a regular file"]),
    ("a directory", "dir", ["directory"]),
]

#: (id, command-line words after the parameters file, words the message must contain)
ARG_CASES = [
    ("duration inf", ["--duration", "inf"], ["--duration"]),
    ("duration nan", ["--duration", "nan"], ["--duration"]),
    ("duration huge", ["--duration", "1e300"], ["--duration"]),
    ("duration negative", ["--duration", "-1"], ["--duration"]),
    ("duration zero", ["--duration", "0"], ["--duration"]),
    ("duration below a sample", ["--duration", "1e-6"], ["--duration", "sample interval"]),
    ("set without name", ["--set", "=1"], ["--set", "NAME=VALUE"]),
    ("set without value", ["--set", "joint.clearance"], ["--set", "NAME=VALUE"]),
    ("set unparsable", ["--set", "joint.clearance=[1"], ["--set", "YAML"]),
    ("set unknown", ["--set", "joint.clearnce=1e-3"], ["joint.clearnce"]),
    ("set out of range", ["--set", "joint.friction_coefficient=-0.1"], ["joint.friction_coefficient"]),
    ("out unknown type", ["--out", "{tmp}/run.txt"], ["--out", ".csv or .mcap"]),
    ("out is a directory", ["--out", "{tmp}"], ["--out", "directory"]),
    ("out below /proc", ["--out", "/proc/run.csv"], ["/proc/run.csv"]),
    ("out below a file", ["--out", "{tmp}/afile/run.csv"], ["afile"]),
    ("out name too long", ["--out", "{tmp}/" + "x" * 300 + ".csv"], ["too long"]),
    ("out disk full", ["--out", "{tmp}/full.csv"], ["full.csv", "No space left"]),
    ("euler unstable", ["--set", "solver.method=paper_euler", "--set", "solver.time_step=1e-3"],
     ["solver.time_step", "stability"]),
    ("diverging scene", ["--set", "socket.angular_velocity=[0, 0, 1e4]", "--set", "model.friction=paper",
                         "--duration", "0.5"], ["diverged"]),
    # issue 22: scenes that hung or were blamed on the wrong parameter; each stops within seconds
    ("steps collapse", ["--set", "joint.clearance=1e-9", "--set", "joint.contact_stiffness=1e13",
                        "--duration", "1"], ["collapsed", "joint.contact_stiffness", "ball.mass"]),
    ("overdamped stiff contact", ["--set", "joint.contact_damping_ratio=10", "--set",
                                  "joint.contact_stiffness=1e13", "--duration", "1"],
     ["stiff", "joint.contact_damping_ratio", "rodas4"]),
    ("amplitude far beyond the clearance", ["--set", "excitation.amplitude=0.5", "--duration", "0.1"],
     ["excitation.amplitude"]),
    ("initial position in the wall", ["--set", "ball.initial_position=[0.5, 0, 0]"],
     ["ball.initial_position", "into the socket"]),
]


def _run(capsys, argv):
    code = main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    return code, [line for line in err if not line.startswith("spherical-joint-sim: ")]  # minus notices


@pytest.mark.parametrize("body, extra, words", [c[1:] for c in FILE_CASES], ids=[c[0] for c in FILE_CASES])
def test_bad_parameters_file_is_one_line_exit_2(tmp_path, capsys, body, extra, words):
    path = tmp_path / "params.yaml"
    path.write_bytes(body if isinstance(body, bytes) else body.encode())
    code, err = _run(capsys, ["simulate", "--params", str(path), "--duration", "0.01",
                              "--out", str(tmp_path / "run.csv"), *extra])
    assert code == 2 and len(err) == 1, err
    assert all(w in err[0] for w in words), err[0]


@pytest.mark.parametrize("args, words", [c[1:] for c in ARG_CASES], ids=[c[0] for c in ARG_CASES])
def test_bad_command_line_is_one_line_exit_2(tmp_path, capsys, args, words):
    params = tmp_path / "params.yaml"
    params.write_text(GOOD)
    (tmp_path / "afile").write_text("")
    os.symlink("/dev/full", tmp_path / "full.csv")
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    argv = ["simulate", "--params", str(params), "--duration", "0.01", "--out", str(tmp_path / "run.csv")]
    code, err = _run(capsys, argv + args)       # a later --duration / --out overrides the default one
    assert code == 2 and len(err) == 1, err
    assert all(w in err[0] for w in words), err[0]


def test_a_failing_plot_keeps_the_samples_and_says_so(tmp_path, capsys, default_params_file):
    out = tmp_path / "run.csv"
    code, err = _run(capsys, ["simulate", "--params", str(default_params_file), "--duration", "0.01",
                              "--out", str(out), "--plot", "/proc/plot.png"])
    assert code == 2 and len(err) == 1 and "--plot" in err[0] and str(out) in err[0], err
    assert len(out.read_text().splitlines()) == 12            # header + 11 samples


def test_parameters_file_that_is_a_directory(tmp_path, capsys):
    code, err = _run(capsys, ["simulate", "--params", str(tmp_path), "--duration", "0.01",
                              "--out", str(tmp_path / "run.csv")])
    assert code == 2 and len(err) == 1 and "directory" in err[0], err


def _special_file(tmp_path, kind: str) -> str:
    if kind == "fifo":
        os.mkfifo(tmp_path / "params.yaml")
        return str(tmp_path / "params.yaml")
    return str(tmp_path) if kind == "dir" else kind


@pytest.mark.parametrize("kind, words", [c[1:] for c in SPECIAL_FILE_CASES], ids=[c[0] for c in SPECIAL_FILE_CASES])
def test_special_parameters_file_is_refused_at_once(tmp_path, capsys, kind, words):
    """A FIFO or standard input would block the read, /dev/zero never ends (it was read to a
    MemoryError at 5.4 GB): refused as not a regular file, without reading."""
    code, err = _run(capsys, ["simulate", "--params", _special_file(tmp_path, kind), "--duration", "0.01",
                              "--out", str(tmp_path / "run.csv")])
    assert code == 2 and len(err) == 1 and all(w in err[0] for w in words), err


#: The node on bad input (before it runs: one line, exit 2): (id, parameters file body, a special
#: file, or None for the good file; -p rules; words the message must contain)
NODE_CASES = [
    ("repeated group", _params("joint:\n  clearance: 2.0e-3\njoint:\n  ball_radius: 0.02"), [], ["'joint'", "twice"]),
    ("FIFO", "fifo", [], ["FIFO"]),
    ("/dev/zero", "/dev/zero", [], ["character device"]),
    ("deep nesting", "a: " + "[" * 3000 + "]" * 3000 + "\n", [], ["nested deeper than"]),
    ("400-digit integer", _params("joint:\n  clearance: " + "9" * 400), [], ["joint.clearance", "400 digits"]),
    ("huge MA coefficient", None, ["excitation.source:=arma", "excitation.arma_ma:=[1.0e300]"],
     ["excitation.arma_ma", "float range"]),
    ("record into a CSV", None, ["node.record:=x.csv"], ["node.record", ".mcap"]),
    ("unstable paper_euler step", None, ["solver.method:=paper_euler", "solver.time_step:=1e-3"],
     ["solver.time_step", "stability limit"]),
]


@pytest.mark.ros
@pytest.mark.parametrize("body, rules, words", [c[1:] for c in NODE_CASES], ids=[c[0] for c in NODE_CASES])
def test_bad_input_to_the_node_is_one_line_exit_2(tmp_path, subprocess_env, default_params_file, body, rules, words):
    import subprocess
    import sys
    if body is None:
        path = str(default_params_file)
    elif body in ("fifo", "/dev/zero"):
        path = _special_file(tmp_path, body)
    else:
        path = str(tmp_path / "params.yaml")
        (tmp_path / "params.yaml").write_text(body)
    cmd = [sys.executable, "-m", "spherical_joint_sim.ros.node", "--ros-args", "--params-file", path]
    for rule in rules:
        cmd += ["-p", rule]
    result = subprocess.run(cmd, env=subprocess_env, capture_output=True, text=True, timeout=120, cwd=tmp_path)
    lines = [line for line in (result.stdout + result.stderr).splitlines() if "invalid parameters" in line]
    assert result.returncode == 2 and len(lines) == 1, result.stdout + result.stderr
    assert "Traceback" not in result.stderr and all(w in lines[0] for w in words), lines[0]
    assert not (tmp_path / "x.csv").exists()


@pytest.mark.parametrize("args, words", [
    (["--max-frequency", "-5"], ["--max-frequency"]), (["--max-frequency", "0"], ["--max-frequency"]),
    (["--max-frequency", "nan"], ["--max-frequency"]), (["--max-order", "0"], ["--max-order"]),
    (["--start", "inf"], ["--start"]), (["--start", "2", "--end", "1"], ["--end"]),
], ids=["max-frequency negative", "max-frequency zero", "max-frequency nan", "max-order zero", "start inf",
        "end before start"])
def test_bad_analyze_arguments_are_one_line_exit_2(tmp_path, capsys, default_params_file, args, words):
    run = tmp_path / "run.csv"
    assert main(["simulate", "--params", str(default_params_file), "--duration", "0.01", "--out", str(run)]) == 0
    capsys.readouterr()
    code, err = _run(capsys, ["analyze", str(run), *args])
    assert code == 2 and len(err) == 1 and all(w in err[0] for w in words), err


@pytest.mark.parametrize("content, words", [(b"", ["MCAP"]), (bytes(range(256)) * 8, ["MCAP"])],
                         ids=["empty", "random bytes"])
def test_analyze_of_a_file_that_is_no_recording(tmp_path, capsys, content, words):
    bad = tmp_path / "run.mcap"
    bad.write_bytes(content)
    code, err = _run(capsys, ["analyze", str(bad)])
    assert code == 2 and len(err) == 1 and all(w in err[0] for w in words), err


def test_the_compile_notice_follows_a_replaced_stderr(capsys):
    """The CLI's log handler writes to the stderr of the moment: one that kept the stream of its first
    call wrote into a closed file after the stream was replaced (seen with a cold kernel cache)."""
    import io
    import logging
    import sys
    from spherical_joint_sim import cli
    cli._log_to_stderr()
    log = logging.getLogger("spherical_joint_sim.simulation.runner")
    first = sys.stderr
    replaced = io.StringIO()
    sys.stderr = replaced
    try:
        log.warning("compiling the dop853 integration kernels")
    finally:
        sys.stderr = first
    assert "spherical-joint-sim: compiling the dop853" in replaced.getvalue()


#: (id, command line ({params}: a good parameters file, {csv}: a CSV of simulate, {mcap}: a recording,
#: {tmp}: the test's directory), exit code, words the one line must contain, words it must not)
COMMAND_CASES = [
    ("simulate plot of no image type", ["simulate", "--params", "{params}", "--duration", "0.01", "--out",
                                         "{tmp}/r.csv", "--plot", "{tmp}/x.txt"], 2, ["--plot", ".txt"], []),
    ("simulate out is the params file", ["simulate", "--params", "{params}", "--duration", "0.01",
                                         "--out", "{params}"], 2, ["--out", "--params", "overwritten"], []),
    ("simulate without --out", ["simulate", "--params", "{params}", "--duration", "0.01"], 2,
     ["--out", "required"], ["usage"]),
    ("unknown subcommand", ["simulat"], 2, ["invalid choice"], ["usage"]),
    ("sweep axis of 1e9 values", ["sweep", "--params", "{params}", "--vary", "joint.clearance=1e-4:1e-3:1000000000",
                                  "--out", "{tmp}/sw"], 2, ["--vary", "10000"], []),
    ("sweep grid of 1e8 runs", ["sweep", "--params", "{params}", "--vary", "joint.clearance=1e-4:1e-3:10000",
                                "--vary", "ball.mass=0.01:0.1:10000", "--out", "{tmp}/sw"], 2, ["at most 1000000"], []),
    ("sweep seed axis", ["sweep", "--params", "{params}", "--vary", "excitation.seed=1.5:2:3", "--out", "{tmp}/sw"],
     2, ["excitation.seed", "--seed"], []),
    ("sweep integer axis of halves", ["sweep", "--params", "{params}", "--vary",
                                      "joint.stiffness_variation_order=1:4:3", "--out", "{tmp}/sw"], 2,
     ["integers", "2.5"], []),
    ("sweep string axis", ["sweep", "--params", "{params}", "--vary", "model.friction=1:2:2", "--out", "{tmp}/sw"],
     2, ["model.friction", "numbers"], []),
    ("sweep no workers", ["sweep", "--params", "{params}", "--vary", "joint.clearance=1e-4:1e-3:2", "--workers", "0",
                          "--out", "{tmp}/sw"], 2, ["--workers"], []),
    ("sweep negative seed", ["sweep", "--params", "{params}", "--vary", "joint.clearance=1e-4:1e-3:2", "--seed", "-1",
                             "--out", "{tmp}/sw"], 2, ["--seed -1"], ["derive_seed"]),
    ("sweep endless runs", ["sweep", "--params", "{params}", "--vary", "joint.clearance=1e-4:1e-3:2", "--duration",
                            "inf", "--out", "{tmp}/sw"], 2, ["--duration"], []),
    ("replay rate 1e-300", ["replay", "{mcap}", "--rate", "1e-300"], 2, ["--rate"], ["usage"]),
    ("replay negative delay", ["replay", "{mcap}", "--delay", "-1"], 2, ["--delay"], []),
    ("replay nan delay", ["replay", "{mcap}", "--delay", "nan"], 2, ["--delay"], []),
    ("replay nan wait", ["replay", "{mcap}", "--wait-subscribers", "nan"], 2, ["--wait-subscribers"], []),
    ("replay no such file", ["replay", "{tmp}/nothere.mcap"], 2, ["nothere.mcap", "no such file"], []),
    ("replay a directory", ["replay", "{tmp}"], 2, ["not a regular file"], []),
    ("replay no recording", ["replay", "{csv}"], 2, ["not an MCAP file"], []),
    ("replay no such topic", ["replay", "{mcap}", "--topics", "nope"], 2, ["--topics nope", "/ball_pose"], []),
    ("analyze plot to a full disk", ["analyze", "{csv}", "--plot", "{tmp}/full.png"], 2, ["--plot", "full.png",
                                                                                          "No space"], []),
    ("analyze plot of no image type", ["analyze", "{csv}", "--plot", "{tmp}/x.txt"], 2, ["--plot", ".txt"], []),
    ("analyze csv holding inf", ["analyze", "{inf}"], 2, ["line 5", "ball_x", "finite"], ["Warning"]),
    ("analyze without a file", ["analyze"], 2, ["path", "required"], ["usage"]),
    ("patterns plot of no image type", ["patterns", "{csv}", "--params", "{params}", "--plot", "{tmp}/x.txt"], 2,
     ["--plot", ".txt"], []),
    ("patterns csv holding inf", ["patterns", "{inf}", "--params", "{params}"], 2, ["line 5", "finite"], []),
]


@pytest.fixture(scope="module")
def inputs(tmp_path_factory, default_params_file):
    """A parameters file, a short CSV of simulate (and one with an inf in line 5) and a recording."""
    from spherical_joint_sim.recording import McapRecorder
    from spherical_joint_sim.recording.synthetic import synthetic_samples
    d = tmp_path_factory.mktemp("inputs")
    params = d / "params.yaml"
    params.write_text(default_params_file.read_text())
    assert main(["simulate", "--params", str(params), "--duration", "0.2", "--out", str(d / "run.csv")]) == 0
    lines = (d / "run.csv").read_text().splitlines(keepends=True)
    row = lines[4].split(",")
    lines[4] = ",".join([row[0], "inf"] + row[2:])
    (d / "inf.csv").write_text("".join(lines))
    with McapRecorder(d / "run.mcap") as rec:
        rec.write(synthetic_samples(100))
    return {"params": str(params), "csv": str(d / "run.csv"), "mcap": str(d / "run.mcap"), "inf": str(d / "inf.csv")}


@pytest.mark.parametrize("argv, code, words, absent", [c[1:] for c in COMMAND_CASES],
                         ids=[c[0] for c in COMMAND_CASES])
def test_bad_command_is_one_line(tmp_path, capsys, inputs, argv, code, words, absent):
    """Every subcommand: bad options, paths and values get one line naming them (no usage block, no
    traceback, no warnings), with the exit code given; a file named as input is left as it was."""
    os.symlink("/dev/full", tmp_path / "full.png")
    before = {k: open(v, "rb").read() for k, v in inputs.items()}
    argv = [a.format(tmp=tmp_path, **inputs) for a in argv]
    try:
        got = main(argv)
    except SystemExit as exc:                   # argparse's exit
        got = exc.code
    err = [line for line in capsys.readouterr().err.strip().splitlines()
           if not (line.startswith("spherical-joint-sim: ") and "compil" in line)]   # minus notices
    assert got == code and len(err) == 1, err
    assert all(w in err[0] for w in words) and not any(w in err[0] for w in absent), err[0]
    assert before == {k: open(v, "rb").read() for k, v in inputs.items()}


def test_replay_help_states_the_rate_contract(capsys):
    """replay --help says what --rate promises (it pointed to a docstring)."""
    with pytest.raises(SystemExit) as exit_:
        main(["replay", "--help"])
    text = capsys.readouterr().out
    assert exit_.value.code == 0 and "docstring" not in text
    assert "never earlier, never skipped" in text and "1000 F messages per second" in text
