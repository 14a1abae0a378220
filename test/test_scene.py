"""Parameters: the default file loads, and every invalid input gives an error naming the parameter."""
from __future__ import annotations

import pytest
import yaml

from spherical_joint_sim.core.parameters import PARAMETERS, ParameterError, flatten, load_yaml
from spherical_joint_sim.core.scene import Scene


def test_default_file_loads_with_design_names(default_params_file):
    scene = Scene.from_yaml(default_params_file)
    assert scene["joint.clearance"] == 1.0e-3
    assert scene["excitation.frequency"] == 800.0
    assert scene["joint.friction_coefficient"] == 0.1
    assert scene["excitation.source"] == "harmonic"
    # the file sets every parameter explicitly (it is the documentation of the defaults)
    doc = yaml.safe_load(default_params_file.read_text())
    assert set(flatten(doc["spherical_joint_sim"]["ros__parameters"])) == set(PARAMETERS)


def test_default_scene_has_relative_spin(default_params_file):
    """With the paper's friction law friction needs relative spin: the default scene has it."""
    s = Scene.from_yaml(default_params_file)
    rel = [a - b for a, b in zip(s["socket.angular_velocity"], s["ball.initial_angular_velocity"])]
    assert max(abs(c) for c in rel) > 0
    assert s.has_friction


def test_yaml_reads_floats_like_ros():
    assert load_yaml("a: 1e-3\nb: 5.0e5\nc: 2") == {"a": 1e-3, "b": 5e5, "c": 2}


def test_round_trip_through_yaml(tmp_path):
    scene = Scene.default().with_values({"joint.clearance": 2e-4, "model.dimension": "planar",
                                         "excitation.direction": [1.0, 0.0, 0.0],
                                         "socket.angular_velocity": [0.0, 0.0, 3.0]})
    path = tmp_path / "p.yaml"
    path.write_text(scene.to_yaml())
    assert Scene.from_yaml(path).values == scene.values


def test_wildcard_node_section(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text("/**:\n  ros__parameters:\n    joint:\n      clearance: 3.0e-4\n")
    assert Scene.from_yaml(path)["joint.clearance"] == 3e-4


@pytest.mark.parametrize("name, value, words", [
    ("joint.clearance", -1e-3, ["joint.clearance", "-0.001", "out of range"]),
    ("ball.mass", 0.0, ["ball.mass", "out of range", "(0.0"]),
    ("socket.mass", -2.0, ["socket.mass", "out of range"]),
    ("joint.contact_stiffness", "stiff", ["joint.contact_stiffness", "expected a number", "str"]),
    ("joint.clearance", True, ["joint.clearance", "expected a number", "bool"]),
    ("joint.clearance", [1e-3], ["joint.clearance", "expected a number"]),
    ("joint.clearance", float("nan"), ["joint.clearance", "finite"]),
    ("excitation.direction", [1.0, 1.0, 0.0], ["excitation.direction", "not a unit vector"]),
    ("excitation.direction", [1.0, 0.0], ["excitation.direction", "3 components"]),
    ("ball.initial_velocity", "fast", ["ball.initial_velocity", "list of numbers"]),
    ("model.contact_law", "hertz", ["model.contact_law", "not allowed", "kelvin_voigt"]),
    ("model.friction", 1, ["model.friction", "expected a string"]),
    ("excitation.seed", 1.5, ["excitation.seed", "integer"]),
    ("node.realtime", "yes", ["node.realtime", "true or false"]),
    ("node.rate", 0.0, ["node.rate", "out of range"]),
])
def test_invalid_values_are_refused_with_their_name(name, value, words):
    with pytest.raises(ParameterError) as err:
        Scene.from_parameters({name: value})
    for w in words:
        assert w in str(err.value)


def test_unknown_names_are_refused():
    with pytest.raises(ParameterError, match=r"unknown parameter\(s\): joint\.clearence"):
        Scene.from_parameters({"joint": {"clearence": 1e-3}})


def test_planar_scene_refuses_out_of_plane_input():
    with pytest.raises(ParameterError, match="excitation.direction.*planar"):
        Scene.from_parameters({"model.dimension": "planar", "excitation.direction": [0.8, 0.0, 0.6]})
    with pytest.raises(ParameterError, match="socket.angular_velocity.*spin about z"):
        Scene.from_parameters({"model.dimension": "planar", "excitation.direction": [1.0, 0.0, 0.0],
                               "socket.angular_velocity": [1.0, 0.0, 0.0]})


def test_bad_files_name_the_file(tmp_path):
    with pytest.raises(ParameterError, match="does not exist"):
        Scene.from_yaml(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("other_node:\n  ros__parameters: {}\n")
    with pytest.raises(ParameterError, match="bad.yaml.*no 'spherical_joint_sim: ros__parameters:'"):
        Scene.from_yaml(bad)
    typo = tmp_path / "typo.yaml"
    typo.write_text("spherical_joint_sim:\n  ros__parameters:\n    ball:\n      mass: -1.0\n")
    with pytest.raises(ParameterError, match="typo.yaml: ball.mass = -1.0 is out of range"):
        Scene.from_yaml(typo)


def test_scene_is_frozen():
    scene = Scene.default()
    with pytest.raises(TypeError):
        scene.values["joint.clearance"] = 1.0
    changed = scene.with_values({"joint.clearance": 5e-4})
    assert scene["joint.clearance"] == 1e-3 and changed["joint.clearance"] == 5e-4


def test_parameter_reference_is_current(repo_root):
    from spherical_joint_sim.core.parameters import parameter_table_markdown
    assert (repo_root / "docs" / "parameters.md").read_text() == parameter_table_markdown()


@pytest.mark.parametrize("key, fqn, applies", [
    ("spherical_joint_sim", "/spherical_joint_sim", True),
    ("spherical_joint_sim", "/cell1/spherical_joint_sim", True),      # the plain name, any namespace
    ("spherical_joint_sim", "/cellA", False),
    ("/spherical_joint_sim", "/cell1/spherical_joint_sim", False),    # fully qualified: the root only
    ("/cell1/spherical_joint_sim", "/cell1/spherical_joint_sim", True),
    ("cell1/spherical_joint_sim", "/cell1/spherical_joint_sim", True),  # from the root, as rcl reads it
    ("/**", "/a/b/cellA", True),
    ("/**/spherical_joint_sim", "/a/b/spherical_joint_sim", True),
    ("/*", "/cellA", True),
    ("/*", "/cell1/cellA", False),
    ("*", "/cellA", True),
    ("/cell1/*", "/cell1/cellA", True),
    ("/cell1/*", "/cell2/cellA", False),
])
def test_node_keys_of_a_parameters_file(key, fqn, applies):
    from spherical_joint_sim.core.parameters import node_key_matches
    assert node_key_matches(key, fqn) is applies


def test_every_matching_section_applies_in_file_order(tmp_path):
    """What the node and simulate both take from a file (one function): every section that applies
    to the node, a later one winning; nested namespace maps are node keys too."""
    from spherical_joint_sim.core.parameters import read_parameters_file, ros_parameters_from_file
    path = tmp_path / "p.yaml"
    path.write_text("/**:\n  ros__parameters:\n    joint: {clearance: 2.0e-4, ball_radius: 0.02}\n"
                    "spherical_joint_sim:\n  ros__parameters:\n    joint: {clearance: 5.0e-4}\n"
                    "cell1:\n  spherical_joint_sim:\n    ros__parameters:\n      ball: {mass: 0.2}\n")
    file = read_parameters_file(path)
    assert [key for key, _ in file.sections] == ["/**", "spherical_joint_sim", "cell1/spherical_joint_sim"]
    assert ros_parameters_from_file(path) == {"joint.clearance": 5e-4, "joint.ball_radius": 0.02}
    assert file.values_for("/cell1/spherical_joint_sim") == {"joint.clearance": 5e-4, "joint.ball_radius": 0.02,
                                                             "ball.mass": 0.2}
    assert file.values_for("/cellA") == {"joint.clearance": 2e-4, "joint.ball_radius": 0.02}
    assert Scene.from_yaml(path)["joint.clearance"] == 5e-4

