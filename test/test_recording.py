"""MCAP recording: the rosbag2 Jazzy contract, read back by rosbags and mcap, crash recovery."""
from __future__ import annotations

import dataclasses
import errno
import io
import json
import os
import signal
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from spherical_joint_sim import recording as R
from spherical_joint_sim.interface import topics as T
from spherical_joint_sim.interface.msgdefs import DEFINITIONS, full_text, msg_files_in, type_hashes
from spherical_joint_sim.recording.mcapfile import ChunkedFile
from spherical_joint_sim.recording.reader import Scan
from spherical_joint_sim.recording.synthetic import synthetic_samples

JAZZY = get_typestore(Stores.ROS2_JAZZY)
TYPE_HASHES = type_hashes()
#: Parameters in their one shape (flat dotted names), as recordings store them.
PARAMS = {"model.dimension": "spatial", "model.contact_law": "kelvin_voigt",
          "joint.clearance": 1.0e-3, "joint.friction_coefficient": 0.1,
          "excitation.direction": [1.0, 0.0, 0.0], "excitation.frequency": 800.0}
NAMES = ["/wrench", "/ball_pose", "/socket_pose", "/excitation"]


def quat_matrix(q):
    """Rotation matrices of unit quaternions (x, y, z, w), written out independently."""
    x, y, z, w = np.moveaxis(q, -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1)], -2)


def jazzy_cdr(type_name: str, stamp: int, frame_id: str, values,
              little_endian: bool = True) -> bytes:
    """A ``*Stamped`` sample message (wrench: 6 values, pose: 7, vector: 3) as rosbags builds
    and serializes it from its Jazzy types: an independent writer of the node's messages."""
    ty = JAZZY.types
    sec, nsec = divmod(int(stamp), 10**9)
    header = ty["std_msgs/msg/Header"](ty["builtin_interfaces/msg/Time"](sec, nsec), frame_id)
    V3 = ty["geometry_msgs/msg/Vector3"]
    if type_name == T.WRENCH_STAMPED:
        body = ty["geometry_msgs/msg/Wrench"](V3(*values[:3]), V3(*values[3:]))
    elif type_name == T.POSE_STAMPED:
        body = ty["geometry_msgs/msg/Pose"](ty["geometry_msgs/msg/Point"](*values[:3]),
                                            ty["geometry_msgs/msg/Quaternion"](*values[3:]))
    else:
        body = V3(*values)
    return JAZZY.serialize_cdr(ty[type_name](header, body), type_name,
                               little_endian=little_endian)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A 3000-sample run written in uneven blocks, small chunks so there are several."""
    path = tmp_path_factory.mktemp("rec") / "run.mcap"
    samples = synthetic_samples(3000, start=5)
    bounds = [0, 1, 700, 701, 2100, 3000]
    with R.McapRecorder(path, PARAMS, chunk_size=64 * 1024) as rec:
        for a, b in zip(bounds, bounds[1:]):
            rec.write(dataclasses.replace(samples, **{
                f.name: getattr(samples, f.name)[a:b] for f in dataclasses.fields(samples)}))
    return path, samples


# --- topics.py -----------------------------------------------------------------------------------
def test_sample_messages_contents():
    s = synthetic_samples(4, start=12345678)       # t = 12345.678 s ...
    msgs = T.sample_messages(s, 1)
    assert msgs[T.WRENCH]["header"] == {"stamp": {"sec": 12345, "nanosec": 679_000_000},
                                        "frame_id": "socket"}
    assert msgs[T.BALL_POSE]["header"]["frame_id"] == "world"
    assert msgs[T.EXCITATION]["header"]["frame_id"] == "world"
    expected_force = quat_matrix(s.socket_orientation[1]).T @ s.force[1]
    f = msgs[T.WRENCH]["wrench"]["force"]
    np.testing.assert_allclose([f["x"], f["y"], f["z"]], expected_force, rtol=1e-12, atol=1e-12)
    p = msgs[T.SOCKET_POSE]["pose"]
    assert [p["orientation"][c] for c in "xyzw"] == list(s.socket_orientation[1])
    assert [msgs[T.EXCITATION]["vector"][c] for c in "xyz"] == list(s.excitation[1])
    assert T.sample_messages(s, -1) == list(T.iter_messages(s))[-1]
    with pytest.raises(IndexError, match="out of range"):
        T.sample_messages(s, 4)


def test_stamps_are_exact_integer_nanoseconds():
    k = np.arange(0, 10**7, 9973)
    ns = T.stamp_ns(k * 1e-3)
    assert np.array_equal(ns, k * 1_000_000)
    sec, nsec = T.split_stamp(np.array([-1_700_000_000, 1_700_000_000]))
    assert sec.tolist() == [-2, 1] and nsec.tolist() == [300_000_000, 700_000_000]


def test_one_sample_blocks_match_vectorised_path():
    s = synthetic_samples(20)
    whole = T.message_values(s)
    for i in range(len(s)):
        row = dataclasses.replace(s, **{f.name: getattr(s, f.name)[i:i + 1]
                                        for f in dataclasses.fields(s)})
        one = T.message_values(row)
        for topic in T.RECORDED_TOPICS:
            np.testing.assert_allclose(one[topic][0], whole[topic][i], rtol=1e-13, atol=1e-12)


def test_one_sample_writes_give_the_same_file(tmp_path):
    """Row (struct, plain-float rotation) and block (numpy) encoders write the same file."""
    s = synthetic_samples(300, start=1)
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    with R.McapRecorder(tmp_path / "a" / "run.mcap", chunk_size=8 * 1024) as rec:
        rec.write(s)
    with R.McapRecorder(tmp_path / "b" / "run.mcap", chunk_size=8 * 1024) as rec:
        for i in range(len(s)):
            rec.write(dataclasses.replace(s, **{f.name: getattr(s, f.name)[i:i + 1]
                                                for f in dataclasses.fields(s)}))
    block = np.frombuffer((tmp_path / "a" / "run.mcap").read_bytes(), np.uint8)
    rows = np.frombuffer((tmp_path / "b" / "run.mcap").read_bytes(), np.uint8)
    assert block.shape == rows.shape
    run_b, run_r = R.read_run(tmp_path / "a" / "run.mcap"), R.read_run(tmp_path / "b" / "run.mcap")
    np.testing.assert_allclose(run_b.force, run_r.force, rtol=1e-13, atol=1e-12)
    np.testing.assert_allclose(run_b.torque, run_r.torque, rtol=1e-13, atol=1e-15)
    # Apart from last-bit differences of the two rotation codes (and the CRCs covering them),
    # every byte is the same.
    assert np.count_nonzero(block != rows) < 0.01 * block.size


def test_socket_axes_round_trip():
    s = synthetic_samples(50)
    body = T.to_socket_axes(s.force, s.socket_orientation)
    np.testing.assert_allclose(body, np.einsum("nji,nj->ni", quat_matrix(s.socket_orientation),
                                               s.force), rtol=1e-12, atol=1e-10)
    np.testing.assert_allclose(T.from_socket_axes(body, s.socket_orientation), s.force,
                               atol=1e-10)


def _share_dir() -> Path | None:
    prefixes = os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) + [sys.prefix]
    for prefix in prefixes:
        if prefix and (Path(prefix) / "share" / "geometry_msgs" / "msg").is_dir():
            return Path(prefix) / "share"
    return None


def test_embedded_definitions_match_installed_msg_files():
    share = _share_dir()
    if share is None:
        pytest.skip("no installed geometry_msgs .msg files to compare with")
    for type_name, text in DEFINITIONS.items():
        assert full_text(type_name, msg_files_in(share)) == text, type_name
        description = json.loads((share / f"{type_name}.json").read_text())
        hashes = {h["type_name"]: h["hash_string"] for h in description["type_hashes"]}
        assert hashes[type_name] == TYPE_HASHES[type_name]


def test_recorded_type_hashes_are_rosbags():
    """The kept RIHS01 hashes are what rosbags computes from its Jazzy store (rosbag2's values)."""
    from spherical_joint_sim.interface.msgdefs import RECORDED_TYPE_HASHES, jazzy_typestore
    assert {name: jazzy_typestore().hash_rihs01(name) for name in DEFINITIONS} == RECORDED_TYPE_HASHES
    assert type_hashes() == RECORDED_TYPE_HASHES
    assert set(RECORDED_TYPE_HASHES) == set(DEFINITIONS) >= {T.TOPICS[b].type for b in T.RECORDED_TOPICS}


def test_embedded_definitions_define_the_jazzy_types():
    """Without a ROS install: each embedded full text parses (rosbags) to types whose RIHS01 hash
    (over every field's name and type, dependencies included) is the Jazzy typestore's."""
    from rosbags.typesys import get_types_from_msg
    for type_name, text in DEFINITIONS.items():
        store = get_typestore(Stores.EMPTY)
        store.register(get_types_from_msg(text, type_name))
        assert store.hash_rihs01(type_name) == JAZZY.hash_rihs01(type_name), type_name
        assert store.generate_msgdef(type_name, ros_version=2) == JAZZY.generate_msgdef(
            type_name, ros_version=2), type_name


def test_definition_layout_is_rosbag2s():
    text = DEFINITIONS[T.WRENCH_STAMPED]
    parts = text.split("\n" + "=" * 80 + "\n")
    assert [p.splitlines()[0] for p in parts[1:]] == [
        "MSG: geometry_msgs/Wrench", "MSG: geometry_msgs/Vector3", "MSG: std_msgs/Header",
        "MSG: builtin_interfaces/Time"]
    assert parts[0].startswith("# A wrench with reference coordinate frame and timestamp")


def test_qos_yaml_is_rosbag2_version_9_form():
    assert R.qos_to_yaml([T.SAMPLE_QOS]) == (
        "- history: keep_last\n  depth: 100\n  reliability: reliable\n  durability: volatile\n"
        "  deadline:\n    sec: 0\n    nsec: 0\n  lifespan:\n    sec: 0\n    nsec: 0\n"
        "  liveliness: automatic\n  liveliness_lease_duration:\n    sec: 0\n    nsec: 0\n"
        "  avoid_ros_namespace_conventions: false")
    assert R.qos_from_yaml(R.qos_to_yaml([T.SAMPLE_QOS, T.CLOCK_QOS])) == [T.SAMPLE_QOS,
                                                                           T.CLOCK_QOS]
    # Version-8 integers as in rosbag2's own jazzy test bags (Fast DDS discovery: history unknown).
    old = R.qos_from_yaml(
        "- history: 3\n  depth: 0\n  reliability: 1\n  durability: 2\n  deadline:\n"
        "    sec: 9223372036\n    nsec: 854775807\n  lifespan:\n    sec: 9223372036\n"
        "    nsec: 854775807\n  liveliness: 1\n  liveliness_lease_duration:\n"
        "    sec: 9223372036\n    nsec: 854775807\n  avoid_ros_namespace_conventions: false")
    assert old == [T.QosSpec(history="unknown", depth=0, reliability="reliable",
                             durability="volatile", deadline_ns=2**63 - 1,
                             lifespan_ns=2**63 - 1, liveliness="automatic",
                             liveliness_lease_duration_ns=2**63 - 1)]


# --- the file as rosbags sees it -----------------------------------------------------------------
def test_rosbags_reads_recording(recorded):
    path, s = recorded
    n = len(s)
    with AnyReader([path], default_typestore=JAZZY) as reader:
        assert sorted(c.topic for c in reader.connections) == sorted(NAMES)
        types = {c.topic: c.msgtype for c in reader.connections}
        assert types == {"/wrench": T.WRENCH_STAMPED, "/ball_pose": T.POSE_STAMPED,
                         "/socket_pose": T.POSE_STAMPED, "/excitation": T.VECTOR3_STAMPED}
        assert reader.message_count == 4 * n
        for c in reader.connections:
            assert c.msgcount == n
            assert c.msgdef.data == DEFINITIONS[c.msgtype]
            q = c.ext.offered_qos_profiles[0]
            assert (q.history.name, q.depth, q.reliability.name, q.durability.name) == (
                "KEEP_LAST", 100, "RELIABLE", "VOLATILE")
        got: dict[str, list] = {name: [] for name in NAMES}
        times: dict[str, list] = {name: [] for name in NAMES}
        for conn, stamp, raw in reader.messages():
            got[conn.topic].append(reader.deserialize(raw, conn.msgtype))
            times[conn.topic].append(stamp)
    ns = (np.arange(5, 5 + n) * 1_000_000).tolist()
    for name in NAMES:
        assert times[name] == ns                       # log time = sim time, monotonic
        assert [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in got[name]] == ns
    body_f = T.to_socket_axes(s.force, s.socket_orientation)
    body_t = T.to_socket_axes(s.torque, s.socket_orientation)
    w = got["/wrench"]
    assert {m.header.frame_id for m in w} == {"socket"}
    assert np.array_equal([[m.wrench.force.x, m.wrench.force.y, m.wrench.force.z] for m in w],
                          body_f)
    assert np.array_equal([[m.wrench.torque.x, m.wrench.torque.y, m.wrench.torque.z]
                           for m in w], body_t)
    for name, pos, ori in (("/ball_pose", s.ball_position, s.ball_orientation),
                           ("/socket_pose", s.socket_position, s.socket_orientation)):
        msgs = got[name]
        assert {m.header.frame_id for m in msgs} == {"world"}
        assert np.array_equal([[m.pose.position.x, m.pose.position.y, m.pose.position.z]
                               for m in msgs], pos)
        assert np.array_equal([[m.pose.orientation.x, m.pose.orientation.y,
                                m.pose.orientation.z, m.pose.orientation.w] for m in msgs], ori)
    assert np.array_equal([[m.vector.x, m.vector.y, m.vector.z] for m in got["/excitation"]],
                          s.excitation)


# --- the file as mcap sees it --------------------------------------------------------------------
def test_mcap_reader_sees_rosbag2_layout(recorded):
    path, s = recorded
    n = len(s)
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        stats = summary.statistics
        assert stats.message_count == 4 * n
        assert stats.channel_count == 4 and stats.schema_count == 3
        assert stats.message_start_time == 5_000_000
        assert stats.message_end_time == (5 + n - 1) * 1_000_000
        assert sorted(stats.channel_message_counts.values()) == [n] * 4
        assert stats.chunk_count == len(summary.chunk_indexes) > 3
        assert stats.metadata_count == 3
        for schema in summary.schemas.values():
            assert schema.encoding == "ros2msg"
            assert schema.data.decode() == DEFINITIONS[schema.name]
        for channel in summary.channels.values():
            assert channel.message_encoding == "cdr"
            assert set(channel.metadata) == {"offered_qos_profiles", "topic_type_hash"}
            assert channel.metadata["offered_qos_profiles"] == R.qos_to_yaml([T.SAMPLE_QOS])
            schema_name = summary.schemas[channel.schema_id].name
            assert channel.metadata["topic_type_hash"] == TYPE_HASHES[schema_name]
        for chunk in summary.chunk_indexes:
            assert chunk.compression == ""
            assert chunk.message_end_time - chunk.message_start_time <= 0.5e9
            assert chunk.uncompressed_size <= 64 * 1024 + 420     # bound: + one sample
        metadata = {}
        for m in reader.iter_metadata():
            metadata.setdefault(m.name, []).append(m.metadata)
        assert json.loads(metadata["spherical_joint_sim"][0]["parameters"]) == PARAMS
        first, final = (yaml.safe_load(m["serialized_metadata"]) for m in metadata["rosbag2"])
        assert first["message_count"] == 0 and first["version"] == 9
        assert final["message_count"] == 4 * n and final["ros_distro"] == "jazzy"
        assert final["storage_identifier"] == "mcap"
        assert final["starting_time"]["nanoseconds_since_epoch"] == 5_000_000
        assert final["duration"]["nanoseconds"] == (n - 1) * 1_000_000
        assert {t["topic_metadata"]["name"]: t["message_count"]
                for t in final["topics_with_message_count"]} == dict.fromkeys(NAMES, n)
        # Decoded by mcap_ros2 as well, in log-time order.
        last = -1
        count = 0
        for _, channel, message, ros_msg in reader.iter_decoded_messages(log_time_order=True):
            assert message.log_time >= last and message.publish_time == message.log_time
            last = message.log_time
            if channel.topic == "/ball_pose":
                k = message.log_time // 1_000_000 - 5
                assert ros_msg.pose.position.x == s.ball_position[k, 0]
            count += 1
        assert count == 4 * n


# --- read_run ------------------------------------------------------------------------------------
def test_read_run_round_trip(recorded):
    path, s = recorded
    run = R.read_run(path)
    assert not run.truncated and len(run) == len(s)
    assert run.parameters == PARAMS
    assert run.topics == dict.fromkeys(NAMES, len(s))
    np.testing.assert_array_equal(run.t, np.arange(5, 5 + len(s)) * 1_000_000 / 1e9)
    np.testing.assert_allclose(run.t, s.t, rtol=1e-15, atol=0)
    np.testing.assert_array_equal(run.ball_position, s.ball_position)
    np.testing.assert_array_equal(run.socket_position, s.socket_position)
    np.testing.assert_array_equal(run.excitation, s.excitation)
    assert run.force_frame == "world"
    np.testing.assert_allclose(run.force, s.force, rtol=0, atol=1e-12)
    np.testing.assert_allclose(run.torque, s.torque, rtol=0, atol=1e-15)


def test_topic_input_excitation_is_held(tmp_path):
    """The node records its excitation input as received: held onto the sample timeline."""
    s = synthetic_samples(100)
    path = tmp_path / "topic.mcap"
    with R.McapRecorder(path, excitation_from_samples=False) as rec:
        rec.write_excitation(0, [1.0, 2.0, 3.0], stamp_ns=123)
        rec.write(dataclasses.replace(s, **{f.name: getattr(s, f.name)[:50]
                                            for f in dataclasses.fields(s)}))
        rec.write_excitation(49_500_000, [4.0, 5.0, 6.0])
        rec.write(dataclasses.replace(s, **{f.name: getattr(s, f.name)[50:]
                                            for f in dataclasses.fields(s)}))
    run = R.read_run(path)
    assert run.topics["/excitation"] == 2 and run.parameters is None
    assert np.array_equal(run.excitation[:50], np.tile([1.0, 2.0, 3.0], (50, 1)))
    assert np.array_equal(run.excitation[50:], np.tile([4.0, 5.0, 6.0], (50, 1)))


def test_sparse_input_stamped_at_sample_times_is_held(tmp_path):
    """An input at 1/10 of the sample rate, stamped with the sample it reacted to: held by log
    time between its messages, not NaN wherever no stamp matches."""
    s = synthetic_samples(100)
    path = tmp_path / "sparse.mcap"
    stamps = T.stamp_ns(s.t)
    with R.McapRecorder(path, excitation_from_samples=False) as rec:
        for k in range(0, 100, 10):
            rec.write_excitation(int(stamps[k]), [float(k), 0.0, 0.0], stamp_ns=int(stamps[k]))
            rec.write(dataclasses.replace(s, **{f.name: getattr(s, f.name)[k:k + 10]
                                                for f in dataclasses.fields(s)}))
    run = R.read_run(path)
    assert not np.isnan(run.excitation).any()
    np.testing.assert_array_equal(run.excitation[:, 0], np.repeat(np.arange(0, 100, 10), 10))


def test_truncated_recording_without_any_input_keeps_its_samples(tmp_path):
    """A topic-input run cut off (no footer) before any input arrived: its samples are still read."""
    s = synthetic_samples(500)
    path = tmp_path / "no_input.mcap"
    with R.McapRecorder(path, excitation_from_samples=False) as rec:
        rec.write(s)
        rec.flush()
        cut = tmp_path / "cut.mcap"
        cut.write_bytes(path.read_bytes())          # as a reader sees the file while it is written
    run = R.read_run(cut)
    assert run.truncated and run.topics.get("/excitation", 0) == 0
    assert len(run) == 500 and run.excitation is not None and np.isnan(run.excitation).all()


def test_foreign_recording_namespaced_without_metadata(tmp_path):
    """A bag written by another writer (rosbags, as `ros2 bag record` would): namespaced topics,
    receive-time log times that differ per topic, no project metadata."""
    s = synthetic_samples(200)
    bag = tmp_path / "bag"
    stamps = T.stamp_ns(s.t)
    values = T.message_values(s)
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conns = {base: writer.add_connection(f"/spherical_joint_sim/{base}", T.TOPICS[base].type,
                                             typestore=JAZZY)
                 for base in (T.WRENCH, T.BALL_POSE, T.SOCKET_POSE)}
        unrelated = writer.add_connection("/spherical_joint_sim/other", T.VECTOR3_STAMPED,
                                          typestore=JAZZY)
        for i in range(len(s)):
            if i == 150:
                continue                                  # one dropped socket_pose below
            stamp = int(stamps[i])
            recv = 1_700_000_000_000_000_000 + stamp
            writer.write(conns[T.WRENCH], recv + 3000,
                         jazzy_cdr(T.WRENCH_STAMPED, stamp, "socket", values[T.WRENCH][i]))
            for base, jitter in ((T.BALL_POSE, 1000), (T.SOCKET_POSE, 2000)):
                if base == T.SOCKET_POSE and i == 149:
                    continue
                writer.write(conns[base], recv + jitter,
                             jazzy_cdr(T.POSE_STAMPED, stamp, "world", values[base][i]))
            if i % 50 == 0:
                writer.write(unrelated, recv,
                             jazzy_cdr(T.VECTOR3_STAMPED, stamp, "world", (9.0, 9.0, 9.0)))
    files = list(bag.glob("*.mcap"))
    assert len(files) == 1
    run = R.read_run(files[0])
    assert not run.truncated and run.parameters is None and run.excitation is None
    assert run.topics["/spherical_joint_sim/ball_pose"] == 199
    assert run.topics["/spherical_joint_sim/socket_pose"] == 198
    keep = np.arange(200) != 150
    np.testing.assert_array_equal(run.ball_position, s.ball_position[keep])
    np.testing.assert_array_equal(run.stamp, stamps[keep])
    np.testing.assert_allclose(run.t, 1.7e9 + s.t[keep] + 1e-6, rtol=0, atol=1e-6)
    expected_socket = s.socket_position[keep].copy()
    expected_socket[149] = np.nan                     # sample 149 lost its socket_pose
    np.testing.assert_array_equal(run.socket_position, expected_socket)
    ok = ~np.isnan(run.force[:, 0])
    np.testing.assert_allclose(run.force[ok], s.force[keep][ok], atol=1e-12)
    assert ok.sum() == 198


def test_ambiguous_and_missing_topics_are_errors(tmp_path):
    path = tmp_path / "no_pose.mcap"
    with R.McapRecorder(path, topics={"wrench": "/wrench"}) as rec:
        rec.write(synthetic_samples(10))
    with pytest.raises(ValueError, match=r"no_pose\.mcap: no \*/ball_pose topic"):
        R.read_run(path)
    with pytest.raises(ValueError, match="must be fully qualified"):
        R.McapRecorder(tmp_path / "x.mcap", topics={"wrench": "wrench"})
    with pytest.raises(ValueError, match="cannot record topic 'clock'"):
        R.McapRecorder(tmp_path / "x.mcap", topics={"clock": "/clock"})
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    with pytest.raises(ValueError, match=r"junk\.mcap is not an MCAP file"):
        R.read_run(junk)


def test_chunk_time_bound_at_low_rate(tmp_path):
    """10 Hz, one sample per write (a paced node): a chunk is on disk once it spans 1 s."""
    path = tmp_path / "slow.mcap"
    with R.McapRecorder(path, chunk_duration=1.0) as rec:
        for k in range(35):
            rec.write(synthetic_samples(1, start=k, dt=0.1))
            assert rec.flushed_message_count == 4 * 11 * ((k + 1) // 11), k
    with open(path, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    assert [(c.message_start_time, c.message_end_time) for c in chunks] == [
        (int(a * 1e8), int(b * 1e8)) for a, b in ((0, 10), (11, 21), (22, 32), (33, 34))]
    with pytest.raises(ValueError, match=r"slow\.mcap is closed"):
        rec.flush()


def test_decreasing_times_are_rejected(tmp_path):
    s = synthetic_samples(5)
    with R.McapRecorder(tmp_path / "back.mcap") as rec:
        with pytest.raises(ValueError, match=r"back\.mcap: sample times must be >= 0 and "
                                             r"non-decreasing"):
            rec.write(dataclasses.replace(s, t=s.t[::-1].copy()))


# --- crash safety --------------------------------------------------------------------------------
def test_torn_tail_recovers_complete_chunks(recorded, tmp_path):
    """Cut the file at many offsets: every complete chunk is recovered, nothing torn is read."""
    path, s = recorded
    data = path.read_bytes()
    with open(path, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    ends = sorted(c.chunk_start_offset + c.chunk_length for c in chunks)
    for cut in (ends[0] - 1, ends[0], ends[1] + 7, ends[2] + 100, len(data) - 20):
        torn = tmp_path / f"cut_{cut}.mcap"
        torn.write_bytes(data[:cut])
        run = R.read_run(torn)
        assert run.truncated
        complete = [c for c in chunks if c.chunk_start_offset + c.chunk_length <= cut]
        # Every complete chunk ends on a sample boundary, so all its samples are whole.
        last = max((c.message_end_time for c in complete), default=None)
        expect = 0 if last is None else last // 1_000_000 - 5 + 1
        assert len(run) == expect
        np.testing.assert_array_equal(run.ball_position, s.ball_position[:expect])


CHILD = r"""
import dataclasses, sys
from recording_helpers import synthetic_samples
from spherical_joint_sim.recording import McapRecorder
rec = McapRecorder(sys.argv[1], {"run": "killed"}, chunk_size=16 * 1024)
k = 0
while True:
    rec.write(synthetic_samples(50, start=k, seed=7))
    k += 50
    print(rec.flushed_message_count, flush=True)
"""


def test_sigkill_mid_recording_recovers_flushed_chunks(tmp_path, subprocess_env, python):
    path = tmp_path / "killed.mcap"
    env = dict(subprocess_env)
    env["PYTHONPATH"] = os.pathsep.join([str(Path(__file__).parent), env["PYTHONPATH"]])
    child = subprocess.Popen([python, "-c", CHILD, str(path)], env=env, stdout=subprocess.PIPE,
                             text=True)
    try:
        flushed = 0
        deadline = time.monotonic() + 20
        while flushed < 20_000 and time.monotonic() < deadline:
            line = child.stdout.readline()
            assert line, "recording child died early"
            flushed = int(line)
        os.kill(child.pid, signal.SIGKILL)
        child.wait(10)
    finally:
        if child.poll() is None:
            child.kill()
    assert child.returncode == -signal.SIGKILL and flushed >= 20_000
    with open(path, "rb") as f, pytest.raises(Exception):
        make_reader(f).get_summary().statistics          # mcap itself needs the summary
    run = R.read_run(path)
    assert run.truncated and run.parameters == {"run": "killed"}
    assert sum(run.topics.values()) >= flushed
    assert len(run) >= flushed // 4
    blocks = [synthetic_samples(50, start=k, seed=7) for k in range(0, len(run) + 50, 50)]
    ball = np.concatenate([b.ball_position for b in blocks])[:len(run)]
    np.testing.assert_array_equal(run.ball_position, ball)
    np.testing.assert_array_equal(run.t, np.arange(len(run)) * 1_000_000 / 1e9)


def test_close_is_idempotent_and_deferred_inside_write(tmp_path, monkeypatch):
    path = tmp_path / "sig.mcap"
    rec = R.McapRecorder(path)
    original = ChunkedFile.add_records

    def interrupted(self, *args):                     # a signal handler calling close() mid-write
        original(self, *args)
        rec.close()

    monkeypatch.setattr(ChunkedFile, "add_records", interrupted)
    rec.write(synthetic_samples(30))
    assert rec.closed
    rec.close()
    with pytest.raises(ValueError, match=r"sig\.mcap is closed"):
        rec.write(synthetic_samples(3))
    with open(path, "rb") as f:
        assert make_reader(f).get_summary().statistics.message_count == 120
    assert not R.read_run(path).truncated


def test_memory_flat_over_long_recording(tmp_path):
    block = synthetic_samples(2000)
    path = tmp_path / "long.mcap"
    tracemalloc.start()
    try:
        with R.McapRecorder(path) as rec:
            for k in range(100):                        # 200 000 samples, 800 000 messages
                rec.write(dataclasses.replace(block, t=block.t + k * 2.0))
                if k == 10:
                    early = tracemalloc.get_traced_memory()[0]
            late = tracemalloc.get_traced_memory()[0]
    finally:
        tracemalloc.stop()
    assert path.stat().st_size > 80e6
    assert late - early < 1_000_000, f"memory grew by {late - early} bytes"


def test_write_speed(tmp_path):
    block = synthetic_samples(10_000)
    start = time.perf_counter()
    with R.McapRecorder(tmp_path / "fast.mcap") as rec:
        for k in range(10):
            rec.write(dataclasses.replace(block, t=block.t + k * 10.0))
    elapsed = time.perf_counter() - start
    assert elapsed < 3.0, f"1e5 samples took {elapsed:.2f} s to record"


def test_records_a_simulated_run(tmp_path, default_params_file):
    """The lead's simulation blocks record and read back (world-axes force, parameters)."""
    from spherical_joint_sim.core.samples import Samples
    from spherical_joint_sim.core.scene import Scene
    from spherical_joint_sim.simulation import Simulation
    scene = Scene.from_yaml(default_params_file)
    path = tmp_path / "sim.mcap"
    blocks = []
    with R.McapRecorder(path, scene.to_parameters()) as rec:
        for block in Simulation(scene).run(0.3, chunk=64):
            rec.write(block)
            blocks.append(block)
    s = Samples.concatenate(blocks)
    run = R.read_run(path)
    assert len(run) == len(s) and run.parameters == json.loads(json.dumps(scene.to_parameters()))
    np.testing.assert_array_equal(run.ball_position, s.ball_position)
    np.testing.assert_array_equal(run.excitation, s.excitation)
    np.testing.assert_allclose(run.force, s.force, rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("n", [1, 37])
def test_write_returns_the_cdr_payloads(tmp_path, n):
    """The node publishes what write() returns: the same bytes cdr_payloads() serializes."""
    s = synthetic_samples(n)
    with R.McapRecorder(tmp_path / "p.mcap") as rec:
        got = rec.write(s)
    want = R.cdr_payloads(s)
    assert set(got) == set(want) == set(T.SAMPLE_TOPICS)
    for topic in T.SAMPLE_TOPICS:
        np.testing.assert_array_equal(got[topic], want[topic])


@pytest.mark.parametrize("n", [0, 1, 37])
def test_write_returns_every_payload_when_a_sample_topic_is_not_recorded(tmp_path, n):
    """Recording only some topics: write() still returns all sample topics' payloads, with
    the recorder's frames, and the file holds only the recorded topics."""
    s = synthetic_samples(max(n, 1))
    s = dataclasses.replace(s, **{f.name: getattr(s, f.name)[:n] for f in dataclasses.fields(s)})
    frames = T.sample_frames("robot_cell_1/world", "robot_cell_1/socket")   # longer rows
    path = tmp_path / "some.mcap"
    with R.McapRecorder(path, topics={T.BALL_POSE: "/ball_pose"}, frames=frames) as rec:
        got = rec.write(s)
    want = R.cdr_payloads(s, frames)
    assert set(got) == set(want) == set(T.SAMPLE_TOPICS)
    for topic in T.SAMPLE_TOPICS:
        assert got[topic].shape == want[topic].shape      # row size depends on the frame id
        np.testing.assert_array_equal(got[topic], want[topic])
    assert R.read_run(path).topics == {"/ball_pose": n}


def test_rosbag2_metadata_written_at_open_lists_the_topics(tmp_path):
    """A recording cut off before close(): its (open-time) rosbag2 metadata names every topic."""
    path = tmp_path / "open.mcap"
    with R.McapRecorder(path) as rec:
        rec.write(synthetic_samples(10))
        rec.flush()
        cut = tmp_path / "cut.mcap"
        cut.write_bytes(path.read_bytes())
    scan = Scan(cut)
    list(scan.records())                            # metadata records are collected on the way
    meta = yaml.safe_load(scan.metadata["rosbag2"]["serialized_metadata"])
    names = {t["topic_metadata"]["name"] for t in meta["topics_with_message_count"]}
    assert names == {f"/{t}" for t in T.RECORDED_TOPICS}


# --- streaming and windowed read-back -------------------------------------------------------------
def _fields(run):
    return {f.name: getattr(run, f.name) for f in dataclasses.fields(run)
            if isinstance(getattr(run, f.name), np.ndarray)}


def _assert_window_is_slice(path, start, end):
    full = R.read_run(path)
    part = R.read_run(path, start=start, end=end)
    keep = np.ones(len(full), dtype=bool)
    if start is not None:
        keep &= full.t >= start
    if end is not None:
        keep &= full.t <= end
    assert len(part) == keep.sum()
    for name, value in _fields(full).items():
        np.testing.assert_array_equal(getattr(part, name), value[keep], err_msg=name)
    assert part.parameters == full.parameters
    assert part.force_frame == (full.force_frame if len(part) else None)   # none read: unknown
    in_window = dict.fromkeys(full.topics, 0)           # every topic's messages in the window
    for m in R.iter_messages(path):
        t = m.log_time / 1e9
        in_window[m.channel.topic] += (start is None or t >= start) and (end is None or t <= end)
    assert part.topics == in_window
    return full, part


@pytest.mark.parametrize("window", [(0.5, 1.2), (0.005, 0.005), (None, 0.0101), (2.9, None),
                                    (1.23456, 2.5), (10.0, 20.0), (0.0, 0.001)])
def test_windowed_read_is_the_slice_of_the_full_read(recorded, window):
    path, _ = recorded
    full, part = _assert_window_is_slice(path, *window)
    if window == (0.5, 1.2):
        assert len(part) == 701 and part.topics["/ball_pose"] == 701


def test_windowed_read_skips_chunks(recorded, monkeypatch):
    """Only the chunks the chunk index places in the window are read."""
    from spherical_joint_sim.recording import reader
    path, _ = recorded
    read = []
    original = reader.Scan._indexed_chunk

    def counting(self, fd, size, index, before):
        read.append(index.chunk_start_offset)
        return original(self, fd, size, index, before)

    monkeypatch.setattr(reader.Scan, "_indexed_chunk", counting)
    R.read_run(path)
    n_all = len(read)
    read.clear()
    R.read_run(path, start=1.0, end=1.05)
    assert n_all > 6 and 1 <= len(read) <= 3


def test_read_run_decodes_only_the_topics_asked_for(recorded):
    """``topics``: the other series are None, the ones asked for as in a full read, windows too."""
    path, _ = recorded
    full = R.read_run(path, start=0.5, end=1.2)
    part = R.read_run(path, start=0.5, end=1.2, topics=(T.EXCITATION,))
    assert part.socket_position is None and part.force is None and part.torque is None
    for name in ("t", "ball_position", "excitation", "stamp"):
        np.testing.assert_array_equal(getattr(part, name), getattr(full, name))
    assert part.topics == full.topics


def test_summary_parsed_once_for_pieces_and_again_when_the_file_changes(tmp_path, monkeypatch):
    """Reading a file in windows parses its summary once; a file written anew is parsed anew."""
    from spherical_joint_sim.recording import summary
    parsed = []
    original = summary._parse_summary
    monkeypatch.setattr(summary, "_parse_summary", lambda f, size: parsed.append(size) or original(f, size))
    path = tmp_path / "run.mcap"
    for n in (1000, 1500):
        with R.McapRecorder(path, PARAMS) as rec:
            rec.write(synthetic_samples(n))
        assert [len(R.read_run(path, start=a, end=a + 0.25)) for a in (0.0, 0.25)] == [251, 251]
        assert len(R.read_run(path)) == n
    assert len(parsed) == 2


def test_windowed_read_of_a_held_input(tmp_path):
    """A sparse input held from before the window: the window still equals the full read's
    slice (the chunk with the last input before the window is read too)."""
    s = synthetic_samples(2000)
    path = tmp_path / "held.mcap"
    stamps = T.stamp_ns(s.t)
    with R.McapRecorder(path, excitation_from_samples=False, chunk_size=8 * 1024) as rec:
        for k in range(0, 2000, 100):
            if k < 1000:
                rec.write_excitation(int(stamps[k]), [float(k), 0.0, 0.0])
            rec.write(dataclasses.replace(s, **{f.name: getattr(s, f.name)[k:k + 100]
                                                for f in dataclasses.fields(s)}))
    full, part = _assert_window_is_slice(path, 1.5, 1.8)
    assert np.all(part.excitation[:, 0] == 900.0)
    cut = tmp_path / "held_cut.mcap"                      # and without a summary
    cut.write_bytes(path.read_bytes()[:-4000])
    _assert_window_is_slice(cut, 1.5, 1.6)


def test_windowed_read_without_summary(recorded, tmp_path):
    path, _ = recorded
    data = path.read_bytes()
    with open(path, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:chunks[-2].chunk_start_offset + chunks[-2].chunk_length + 5])
    full, part = _assert_window_is_slice(cut, 0.8, 1.9)
    assert full.truncated and part.truncated and len(part) == 1101


def test_window_errors_name_the_file(recorded):
    path, _ = recorded
    with pytest.raises(ValueError, match=r"run\.mcap: window start 2\.0 s is after its end"):
        R.read_run(path, start=2.0, end=1.0)
    with pytest.raises(ValueError, match=r"run\.mcap: window end must be a finite number"):
        R.read_run(path, end=float("nan"))


def test_foreign_layout_reads_via_rosbags(tmp_path):
    """Big-endian CDR and a frame id that changes from message to message do not fit the
    vectorised layout: those messages are decoded by rosbags, with the same result."""
    s = synthetic_samples(120)
    bag = tmp_path / "bag"
    stamps = T.stamp_ns(s.t)
    values = T.message_values(s)
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conns = {base: writer.add_connection(f"/{base}", T.TOPICS[base].type, typestore=JAZZY)
                 for base in (T.WRENCH, T.BALL_POSE, T.SOCKET_POSE)}
        for i in range(len(s)):
            stamp = int(stamps[i])
            writer.write(conns[T.WRENCH], stamp,
                         jazzy_cdr(T.WRENCH_STAMPED, stamp, "socket", values[T.WRENCH][i],
                                   little_endian=False))
            for base in (T.BALL_POSE, T.SOCKET_POSE):
                frame = "world" if base == T.SOCKET_POSE else "w" * (1 + i % 5)
                writer.write(conns[base], stamp,
                             jazzy_cdr(T.POSE_STAMPED, stamp, frame, values[base][i]))
    (path,) = bag.glob("*.mcap")
    from spherical_joint_sim.recording import run as run_module
    slow = []
    original = run_module._Series._slow

    def counting(self, data, offsets):
        slow.append((self.info.topic, len(offsets)))
        return original(self, data, offsets)

    run_module._Series._slow = counting
    try:
        run = R.read_run(path)
    finally:
        run_module._Series._slow = original
    assert {topic for topic, _ in slow} == {"/wrench", "/ball_pose"}
    assert sum(n for topic, n in slow if topic == "/wrench") == len(s)
    assert not run.truncated and len(run) == len(s)
    np.testing.assert_array_equal(run.ball_position, s.ball_position)
    np.testing.assert_array_equal(run.socket_position, s.socket_position)
    np.testing.assert_allclose(run.force, s.force, atol=1e-12)
    np.testing.assert_allclose(run.torque, s.torque, atol=1e-15)


def test_read_run_memory_is_the_result_plus_a_chunk(tmp_path):
    """Streaming read-back: the peak of traced allocations stays near the arrays returned."""
    block = synthetic_samples(5000, dt=1e-4)
    path = tmp_path / "long.mcap"
    with R.McapRecorder(path) as rec:
        for k in range(40):                               # 200 000 samples, ~97 MB
            rec.write(dataclasses.replace(block, t=block.t + k * 0.5))
    tracemalloc.start()
    try:
        run = R.read_run(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    owners = {}
    for a in _fields(run).values():
        while isinstance(a.base, np.ndarray):
            a = a.base
        owners[id(a)] = a.nbytes
    result = sum(owners.values())                          # ~40 MB (the old reader: 3.2x file)
    assert len(run) == 200_000
    assert peak < 1.5 * result + 4e6 and peak < 0.6 * path.stat().st_size, (peak, result)


# --- full disks and damaged files ----------------------------------------------------------------
class FullDisk(io.FileIO):
    """A file on a disk with ``room`` bytes: writes are cut there, then fail with ENOSPC. With
    ``stuck``, every write fails after the first failure (truncating frees nothing)."""

    def __init__(self, path, room: int, stuck: bool = False):
        super().__init__(path, "w")
        self.room, self.stuck, self.failed = room, stuck, False

    def write(self, data):
        left = self.room - self.tell()
        if (self.failed and self.stuck) or left <= 0:
            self.failed = True
            raise OSError(errno.ENOSPC, "No space left on device")
        return super().write(bytes(data[:left]))


def test_first_chunks_are_small_and_grow(tmp_path):
    path = tmp_path / "grow.mcap"
    with R.McapRecorder(path) as rec:
        rec.write(synthetic_samples(3000, dt=1e-4))         # 10 kHz: size-bound chunks
    with open(path, "rb") as f:
        sizes = [c.uncompressed_size for c in make_reader(f).get_summary().chunk_indexes]
    row = 4 * 121                                             # one sample's four records
    for k, size in enumerate(sizes[:-1]):
        bound = min(R.DEFAULT_CHUNK_SIZE, R.DEFAULT_FIRST_CHUNK_SIZE * 2**k)
        assert bound <= size < bound + row, (k, size)
    assert sizes[0] < 17 * 1024 and max(sizes) <= R.DEFAULT_CHUNK_SIZE + row



@pytest.mark.parametrize("first, kept", [(R.DEFAULT_FIRST_CHUNK_SIZE, 276),
                                         (R.DEFAULT_CHUNK_SIZE, 0)])
def test_small_disk_keeps_the_small_first_chunks(tmp_path, first, kept):
    """docs/recording.md's figure: on a 200 kB disk a 1 kHz run keeps its first 276 samples in
    3 chunks with the growing bound, none with one 256 KiB bound from the start."""
    path = tmp_path / "small.mcap"
    s = synthetic_samples(2000)
    rec = R.McapRecorder(path, stream=FullDisk(path, 200_000), first_chunk_size=first)
    with pytest.raises(OSError, match="No space left"):
        for k in range(0, len(s), 500):
            rec.write(dataclasses.replace(s, **{f.name: getattr(s, f.name)[k:k + 500]
                                                for f in dataclasses.fields(s)}))
    assert len(R.read_run(path)) == kept
    assert f"in {3 if kept else 0} chunks, with summary" in str(rec.error)


def test_disk_smaller_than_one_chunk_keeps_a_readable_file(tmp_path):
    """ENOSPC on a 200 kB disk: one clear error naming the file, the complete chunks kept and
    the file finished with a summary in the room the cut-off chunk freed; close() is quiet."""
    path = tmp_path / "full.mcap"
    s = synthetic_samples(20_000, dt=1e-4)
    rec = R.McapRecorder(path, PARAMS, stream=FullDisk(path, 200_000))
    errors = []
    for k in range(0, 20_000, 500):
        try:
            rec.write(dataclasses.replace(s, **{f.name: getattr(s, f.name)[k:k + 500]
                                                for f in dataclasses.fields(s)}))
        except OSError as exc:
            errors.append(exc)
            break
    assert len(errors) == 1 and errors[0].errno == errno.ENOSPC
    assert "full.mcap" in str(errors[0]) and "with summary" in str(errors[0])
    rec.close()
    rec.close()
    with pytest.raises(ValueError, match=r"full\.mcap is closed after a write error"):
        rec.write(synthetic_samples(3))
    assert path.stat().st_size <= 200_000
    run = R.read_run(path)
    kept = rec.flushed_message_count // 4
    assert not run.truncated and kept >= 200 and len(run) == kept
    np.testing.assert_array_equal(run.ball_position, s.ball_position[:kept])
    assert run.parameters == PARAMS
    with open(path, "rb") as f:                               # mcap's indexed reader too
        assert make_reader(f).get_summary().statistics.message_count == 4 * kept


def test_write_error_without_room_for_the_summary(tmp_path):
    path = tmp_path / "stuck.mcap"
    rec = R.McapRecorder(path, stream=FullDisk(path, 100_000, stuck=True))
    with pytest.raises(OSError, match=r"stuck\.mcap: No space left on device; recording closed, "
                                      r"kept \d+ messages in \d+ chunks \(no room"):
        for k in range(100):
            rec.write(synthetic_samples(500, start=500 * k))
    rec.close()
    run = R.read_run(path)
    assert run.truncated and len(run) == rec.flushed_message_count // 4 > 0
    np.testing.assert_array_equal(run.ball_position,
                                  synthetic_samples(500).ball_position[:len(run)])


def test_write_error_in_close_is_reported_once(tmp_path):
    path = tmp_path / "late.mcap"
    stream = FullDisk(path, 10**9)
    rec = R.McapRecorder(path, stream=stream)
    rec.write(synthetic_samples(100))
    stream.room = stream.tell() + 1000                       # the last chunk does not fit
    with pytest.raises(OSError, match=r"late\.mcap: No space left"):
        rec.close()
    rec.close()
    assert R.read_run(path).lost == ()


@pytest.fixture(scope="module")
def ten_chunks(tmp_path_factory):
    path = tmp_path_factory.mktemp("damage") / "ten.mcap"
    s = synthetic_samples(5001)
    with R.McapRecorder(path, first_chunk_size=R.DEFAULT_CHUNK_SIZE) as rec:
        rec.write(s)
    with open(path, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    assert len(chunks) == 10
    return path, s, chunks


def test_flipped_bit_loses_one_chunk_and_says_so(ten_chunks, tmp_path):
    """One flipped bit in chunk 2 of 10 of a complete file: the other nine chunks are read and
    the damage is reported (the reader used to stop there: 501 of 5001 samples)."""
    path, s, chunks = ten_chunks
    data = bytearray(path.read_bytes())
    c = chunks[1]
    data[c.chunk_start_offset + c.chunk_length // 2] ^= 0x10
    bad = tmp_path / "flipped.mcap"
    bad.write_bytes(bytes(data))
    run = R.read_run(bad)
    lost_samples = {k for k in range(5001)
                    if c.message_start_time <= k * 1_000_000 <= c.message_end_time}
    keep = np.array([k not in lost_samples for k in range(5001)])
    assert not run.truncated and len(run) == keep.sum() == 4500
    assert run.lost_chunks == 1 and run.lost_messages == 4 * len(lost_samples)
    (lost,) = run.lost
    assert lost.file_offset == c.chunk_start_offset and "CRC" in lost.reason
    assert (lost.start_time, lost.end_time) == (c.message_start_time, c.message_end_time)
    np.testing.assert_array_equal(run.ball_position, s.ball_position[keep])
    np.testing.assert_allclose(run.force, s.force[keep], atol=1e-12)
    lost = []
    assert sum(1 for _ in R.iter_messages(bad, lost=lost)) == 4 * 4500
    assert lost == list(run.lost)
    # the same damage in a file cut off before its summary
    cut = tmp_path / "flipped_cut.mcap"
    cut.write_bytes(bytes(data[:chunks[-1].chunk_start_offset]))
    run = R.read_run(cut)
    assert run.truncated and run.lost_chunks == 1 and run.lost_messages == 2004
    assert len(run) == 4500 - 492


@pytest.mark.parametrize("cut", [False, True])
def test_malformed_qos_is_named(tmp_path, cut):
    """Bad offered_qos_profiles: an error naming the file, the topic and the metadata, with or
    without the summary (it used to be "no */ball_pose topic; topics: none" without)."""
    from spherical_joint_sim.recording import writer
    path = tmp_path / "qos.mcap"
    original = writer.qos_to_yaml
    writer.qos_to_yaml = lambda profiles: "- history: [unclosed"
    try:
        with R.McapRecorder(path) as rec:
            rec.write(synthetic_samples(10))
            rec.flush()
            if cut:
                (tmp_path / "cut.mcap").write_bytes(path.read_bytes())
    finally:
        writer.qos_to_yaml = original
    with pytest.raises(ValueError, match=r"\.mcap: topic /wrench: bad offered_qos_profiles"):
        R.read_run(tmp_path / "cut.mcap" if cut else path)


def test_frames_of_a_namespaced_cell_are_recorded_and_read_back(tmp_path):
    """Two cells on one graph must not share frame ids: the recorder writes the frames it is given
    (and returns the payloads the node publishes with them); readers decode them."""
    frames = T.sample_frames("cell1/world", "cell1/socket")
    samples = synthetic_samples(20)
    path = tmp_path / "cell1.mcap"
    with R.McapRecorder(path, frames=frames) as rec:
        payloads = rec.write(samples)
    assert all(bytes(payloads[t][0]) == bytes(R.cdr_payloads(samples, frames)[t][0]) for t in T.SAMPLE_TOPICS)
    typestore = get_typestore(Stores.ROS2_JAZZY)
    with AnyReader([path], default_typestore=typestore) as reader:
        seen = {}
        for conn, _, raw in reader.messages():
            seen.setdefault(conn.topic, reader.deserialize(raw, conn.msgtype).header.frame_id)
    assert seen == {"/wrench": "cell1/socket", "/ball_pose": "cell1/world", "/socket_pose": "cell1/world",
                    "/excitation": "cell1/world"}
    run = R.read_run(path)
    np.testing.assert_allclose(run.ball_position, samples.ball_position)


def _stamped_variants(payload: bytes) -> dict[str, bytes]:
    """A sample message and ways to damage it (or not: big endian, trailing bytes)."""
    frame_len = int.from_bytes(payload[12:16], "little")
    values_at = len(payload) - (len(payload) - 16 - frame_len) // 8 * 8
    big = bytearray(b"\x00\x00\x00\x00")
    big += payload[4:8][::-1] + payload[8:12][::-1] + payload[12:16][::-1] + payload[16:values_at]
    for i in range(values_at, len(payload), 8):
        big += payload[i:i + 8][::-1]
    not_utf8 = bytearray(payload)
    not_utf8[16] = 0xFF
    no_nul = bytearray(payload)
    no_nul[15 + frame_len] = ord("x")
    long_frame = bytearray(payload)
    long_frame[12:16] = (frame_len + 40).to_bytes(4, "little")
    empty_frame = payload[:12] + (0).to_bytes(4, "little") + b"\0" * 4 + payload[values_at:]
    return {"as written": payload, "empty frame id": empty_frame, "big endian": bytes(big), "trailing bytes": payload + b"\0" * 8,
            "one float short": payload[:-8], "one byte short": payload[:-1], "frame id not UTF-8": bytes(not_utf8),
            "frame id not terminated": bytes(no_nul), "frame length past the floats": bytes(long_frame),
            "a String": b"\x00\x01\x00\x00\x06\x00\x00\x00hello\x00", "empty": b"",
            "bad encapsulation": b"\x07" + payload[1:]}


def test_stamped_layout_check_agrees_with_rclpy_deserializer():
    """replay checks the sample types' layout instead of deserializing each message: the check
    accepts exactly what rclpy's deserializer reads back as the same message type."""
    from rclpy.serialization import deserialize_message
    from spherical_joint_sim.recording.cdr import STAMPED_VALUES, stamped_payload_ok
    from spherical_joint_sim.ros.qos import message_class
    payloads = R.cdr_payloads(synthetic_samples(2, seed=3))
    for topic in T.SAMPLE_TOPICS:
        type_name = T.TOPICS[topic].type
        decoded = set()
        for name, data in _stamped_variants(bytes(payloads[topic][1])).items():
            try:
                deserialize_message(data, message_class(type_name))
                decoded.add(name)
            except Exception:
                pass
            assert stamped_payload_ok(data, STAMPED_VALUES[type_name]) == (name in decoded), (topic, name)
        assert decoded == {"as written", "empty frame id", "big endian", "trailing bytes",
                           "frame id not UTF-8", "frame id not terminated"}, topic


def test_parameter_changes_are_recorded_with_their_time(tmp_path):
    """write_parameter_change: a Metadata record per change; read_run gives the changes, the values
    in force at any time and per sample, in full and windowed reads, and from a cut-off file; rosbags
    (an independent reader) still reads the file, and mcap's reader lists the records."""
    path = tmp_path / "changes.mcap"
    with R.McapRecorder(path, PARAMS) as rec:
        rec.write(synthetic_samples(500))
        rec.write_parameter_change(500_000_000, {"joint.clearance": 5e-4})
        rec.write(synthetic_samples(500, start=500))
        rec.write_parameter_change(800_000_000, {"joint": {"friction_coefficient": 0.2},
                                                 "joint.clearance": 2e-4})
        rec.write(synthetic_samples(500, start=1000))
        with pytest.raises(ValueError, match="negative log time"):
            rec.write_parameter_change(-1, {"joint.clearance": 1e-3})
    run = R.read_run(path)
    assert [(c.log_time, c.values) for c in run.parameter_changes] == [
        (500_000_000, {"joint.clearance": 5e-4}),
        (800_000_000, {"joint.friction_coefficient": 0.2, "joint.clearance": 2e-4})]
    assert run.parameters == PARAMS                                   # the start's, unchanged
    assert run.parameters_at(0.499)["joint.clearance"] == 1e-3
    assert run.parameters_at(0.5)["joint.clearance"] == 5e-4
    assert run.parameters_at(1.0) == {**PARAMS, "joint.clearance": 2e-4, "joint.friction_coefficient": 0.2}
    clearance = run.parameter_values("joint.clearance")
    expect = np.where(run.t < 0.5, 1e-3, np.where(run.t < 0.8, 5e-4, 2e-4))
    np.testing.assert_array_equal(clearance, expect)
    assert run.parameter_values("no.such") is None
    window = R.read_run(path, start=0.9, end=1.0)                     # changes before the window too
    assert window.parameter_changes == run.parameter_changes
    np.testing.assert_array_equal(window.parameter_values("joint.clearance"), 2e-4)
    data = path.read_bytes()
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
        names = [m.name for m in make_reader(f).iter_metadata()]
    assert names.count("spherical_joint_sim.parameter_change") == 2
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:summary.chunk_indexes[-1].chunk_start_offset])
    assert R.read_run(cut).parameter_changes == run.parameter_changes
    with AnyReader([path]) as reader:
        assert sum(1 for _ in reader.messages()) == 4 * 1500


def test_old_recordings_with_nested_parameters_still_read(tmp_path):
    """Before the one parameter shape, recordings stored the parameters nested; they read as the
    flat map."""
    path = tmp_path / "old.mcap"
    nested = {"joint": {"clearance": 5e-4}, "ball": {"mass": 0.05}}
    with R.McapRecorder(path, nested) as rec:                  # the recorder flattens it ...
        rec.write(synthetic_samples(20))
    assert R.read_run(path).parameters == {"joint.clearance": 5e-4, "ball.mass": 0.05}
    # ... and a file whose metadata holds the nested JSON (as 939b1c8 wrote) reads flat
    from mcap.writer import Writer
    old_file = tmp_path / "nested.mcap"
    with open(old_file, "wb") as f:
        w = Writer(f)
        w.start("ros2", "test")
        w.add_metadata("spherical_joint_sim", {"parameters": json.dumps(nested)})
        schema = w.register_schema(T.POSE_STAMPED, "ros2msg", DEFINITIONS[T.POSE_STAMPED].encode())
        channel = w.register_channel("/ball_pose", "cdr", schema)
        for k in range(5):
            w.add_message(channel, k * 1000, jazzy_cdr(T.POSE_STAMPED, k * 1000, "world",
                                                       [0, 0, 0, 0, 0, 0, 1]), k * 1000)
        w.finish()
    assert R.read_run(old_file).parameters == {"joint.clearance": 5e-4, "ball.mass": 0.05}
