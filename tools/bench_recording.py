#!/usr/bin/env python3
"""Recording speed: write N samples with McapRecorder and with the library's mcap.writer.Writer,
read them back with read_run, and decode the messages with rosbags against mcap_ros2. Prints
seconds; run from the checkout:

    python tools/bench_recording.py [--samples 100000] [--repeat 3]

``--read-only FILE`` times ``read_run`` of an existing recording alone in this process and prints
its peak RSS (the whole process), so that long recordings can be measured without the rest:

    python tools/bench_recording.py --make /tmp/long.mcap --samples 1000000
    python tools/bench_recording.py --read-only /tmp/long.mcap

``--serialize`` times only the serialization of the sample messages, per message, against rosbags
and mcap_ros2 (the figures in ``recording/cdr.py``).
"""
from __future__ import annotations

import argparse
import resource
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from spherical_joint_sim.interface import topics as T  # noqa: E402
from spherical_joint_sim.interface.msgdefs import DEFINITIONS, type_hash  # noqa: E402
from spherical_joint_sim.recording import (DEFAULT_CHUNK_SIZE, LIBRARY, McapRecorder,  # noqa: E402
                                           qos_to_yaml, read_run)
from spherical_joint_sim.recording.cdr import RECORD_HEADER, message_records  # noqa: E402
from spherical_joint_sim.recording.synthetic import synthetic_samples  # noqa: E402


def blocks_of(samples: int, block: int, dt: float = 1e-3):
    """The run as simulate hands it over: blocks of ``block`` samples (synthetic values)."""
    return [synthetic_samples(min(block, samples - s), start=s, dt=dt)
            for s in range(0, samples, block)]


def write_recorder(path: Path, blocks) -> None:
    with McapRecorder(path, {"bench": True}) as rec:
        for b in blocks:
            rec.write(b)


def write_library(path: Path, blocks) -> None:
    """The same messages through ``mcap.writer.Writer`` (uncompressed chunks of the recorder's
    size, CRCs on, raw CDR payloads from the recorder's vectorised rows: no mcap_ros2)."""
    from mcap.writer import CompressionType, Writer
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=DEFAULT_CHUNK_SIZE, compression=CompressionType.NONE)
        w.start(profile="ros2", library=LIBRARY)
        schemas, channels = {}, {}
        for base in T.RECORDED_TOPICS:
            spec = T.TOPICS[base]
            if spec.type not in schemas:
                schemas[spec.type] = w.register_schema(spec.type, "ros2msg",
                                                       DEFINITIONS[spec.type].encode())
            channels[base] = w.register_channel(
                "/" + base, "cdr", schemas[spec.type],
                {"offered_qos_profiles": qos_to_yaml([spec.qos]),
                 "topic_type_hash": type_hash(spec.type)})
        for b in blocks:
            stamps = T.stamp_ns(b.t)
            values = T.message_values(b)
            rows = [(channels[base], message_records(0, T.TOPICS[base].frame_id, stamps, stamps,
                                                     values[base])[:, RECORD_HEADER:])
                    for base in T.RECORDED_TOPICS]
            for i, stamp in enumerate(stamps.tolist()):
                for channel, payload in rows:
                    w.add_message(channel, stamp, payload[i].tobytes(), stamp)
        w.finish()


def best(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024    # Linux: kB


def read_only(path: Path, start, end) -> int:
    rss0 = peak_rss_mb()
    t0 = time.perf_counter()
    window = {k: v for k, v in (("start", start), ("end", end)) if v is not None}
    run = read_run(path, **window)
    elapsed = time.perf_counter() - t0
    size = path.stat().st_size
    print(f"read_run {path.name} ({size / 1e6:.1f} MB, window {start}..{end}): "
          f"{len(run)} samples in {elapsed:.3f} s ({elapsed / max(len(run), 1) * 1e6:.2f} us "
          f"a sample); peak RSS {peak_rss_mb():.0f} MB (before reading {rss0:.0f} MB)")
    return 0


def serialize(samples: int, block: int) -> int:
    """Per-message cost of serializing the sample messages: ``cdr_payloads`` on blocks, rosbags'
    ``serialize_cdr`` of message objects already built, ``mcap_ros2``'s ``Writer.write_message``
    from dicts (into memory, chunking included)."""
    import io
    from mcap_ros2.writer import Writer as Ros2Writer
    from rosbags.typesys import Stores, get_typestore

    from spherical_joint_sim.recording import cdr_payloads
    blocks = blocks_of(samples, block)
    n = samples * len(T.SAMPLE_TOPICS)
    t0 = time.perf_counter()
    for b in blocks:
        cdr_payloads(b)
    ours = (time.perf_counter() - t0) / n
    few = synthetic_samples(min(2000, samples))
    dicts = [m for i in range(len(few)) for m in
             ((topic, T.sample_messages(few, i)[topic]) for topic in T.SAMPLE_TOPICS)]
    store = get_typestore(Stores.ROS2_JAZZY)
    objects = [(T.TOPICS[topic].type, _rosbags_message(store, T.TOPICS[topic].type, msg))
               for topic, msg in dicts]
    t0 = time.perf_counter()
    for type_name, msg in objects:
        store.serialize_cdr(msg, type_name)
    rosbags = (time.perf_counter() - t0) / len(objects)
    writer = Ros2Writer(io.BytesIO())
    schemas = {T.TOPICS[t].type: writer.register_msgdef(T.TOPICS[t].type,
                                                       DEFINITIONS[T.TOPICS[t].type])
               for t in T.SAMPLE_TOPICS}
    t0 = time.perf_counter()
    for k, (topic, msg) in enumerate(dicts):
        writer.write_message("/" + topic, schemas[T.TOPICS[topic].type], msg, log_time=k)
    ros2 = (time.perf_counter() - t0) / len(dicts)
    writer.finish()
    print(f"serialize the sample messages, per message ({samples} samples in blocks of {block}; "
          f"{len(dicts)} messages for the others):")
    print(f"  cdr_payloads:                      {ours * 1e6:.2f} us")
    print(f"  rosbags serialize_cdr (built):     {rosbags * 1e6:.2f} us")
    print(f"  mcap_ros2 Writer.write_message:    {ros2 * 1e6:.2f} us")
    return 0


def _rosbags_message(store, type_name: str, value):
    """A rosbags message object from the plain dict of ``topics.sample_messages``."""
    if not isinstance(value, dict):
        return value
    fields = store.fielddefs[type_name][1]          # (name, (node type, field type name))
    return store.types[type_name](**{name: _rosbags_message(store, spec[1], value[name])
                                      for name, spec in fields})


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=100_000)
    ap.add_argument("--block", type=int, default=4096,
                    help="samples per write (simulate's block size)")
    ap.add_argument("--repeat", type=int, default=3, help="runs per figure (best is printed)")
    ap.add_argument("--make", type=Path, help="only write a recording of --samples (10 kHz) here")
    ap.add_argument("--read-only", type=Path, help="only time read_run of this recording")
    ap.add_argument("--serialize", action="store_true",
                    help="only time serializing the sample messages, per message: cdr_payloads "
                         "against rosbags and mcap_ros2")
    ap.add_argument("--start", type=float, help="with --read-only: window start [s]")
    ap.add_argument("--end", type=float, help="with --read-only: window end [s]")
    args = ap.parse_args()
    if args.read_only:
        return read_only(args.read_only, args.start, args.end)
    if args.serialize:
        return serialize(args.samples, args.block)
    if args.make:
        block = 10_000
        write_recorder(args.make, (synthetic_samples(min(block, args.samples - s), start=s,
                                                     dt=1e-4)
                                   for s in range(0, args.samples, block)))
        print(f"wrote {args.samples} samples to {args.make} "
              f"({args.make.stat().st_size / 1e6:.1f} MB)")
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.mcap"
        lib_path = Path(tmp) / "library.mcap"
        blocks = blocks_of(args.samples, args.block)
        t_write = t_lib = float("inf")
        for _ in range(args.repeat):                 # interleaved: the machine is noisy
            t_write = min(t_write, best(lambda: write_recorder(path, blocks), 1))
            t_lib = min(t_lib, best(lambda: write_library(lib_path, blocks), 1))
        t_read = best(lambda: read_run(path), args.repeat)
        run = read_run(path)
        assert len(run.t) == args.samples
        assert len(read_run(lib_path)) == args.samples

        from mcap.reader import make_reader
        from mcap_ros2.decoder import DecoderFactory
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
        t0 = time.perf_counter()
        with open(path, "rb") as f:
            n_mcap = sum(1 for _ in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages())
        t_mcap = time.perf_counter() - t0
        t0 = time.perf_counter()
        with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
            n_rosbags = sum(1 for c, _, raw in reader.messages() if reader.deserialize(raw, c.msgtype))
        t_rosbags = time.perf_counter() - t0
        assert n_mcap == n_rosbags
        print(f"{args.samples} samples ({n_mcap} messages, {path.stat().st_size / 1e6:.1f} MB), "
              f"best of {args.repeat}")
        print(f"  write, McapRecorder (blocks of {args.block}):         {t_write:.3f} s")
        print(f"  write, mcap.writer.Writer (same CDR, per message): {t_lib:.3f} s  "
              f"({t_lib / t_write:.1f}x McapRecorder)")
        print(f"  read_run:                                          {t_read:.3f} s")
        print(f"  decode all messages, mcap_ros2:                    {t_mcap:.3f} s")
        print(f"  decode all messages, rosbags:                      {t_rosbags:.3f} s  "
              f"(mcap_ros2 / rosbags = {t_mcap / t_rosbags:.1f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
