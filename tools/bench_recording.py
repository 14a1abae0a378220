#!/usr/bin/env python3
"""Recording speed: write N samples with McapRecorder, read them back with read_run, and decode the
messages with rosbags (what read_run uses) against mcap_ros2. Prints seconds; run from the checkout:

    python tools/bench_recording.py [--samples 100000]
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "test"))

from recording_helpers import synthetic_samples  # noqa: E402

from spherical_joint_sim.recording import McapRecorder, read_run  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=100_000)
    ap.add_argument("--block", type=int, default=4096, help="samples per write (simulate's block size)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.mcap"
        blocks = [synthetic_samples(min(args.block, args.samples - s), start=s)
                  for s in range(0, args.samples, args.block)]
        t0 = time.perf_counter()
        with McapRecorder(path, {"bench": True}) as rec:
            for b in blocks:
                rec.write(b)
        t_write = time.perf_counter() - t0
        t0 = time.perf_counter()
        run = read_run(path)
        t_read = time.perf_counter() - t0
        assert len(run.t) == args.samples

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
        print(f"{args.samples} samples ({n_mcap} messages, {path.stat().st_size / 1e6:.1f} MB)")
        print(f"  write (McapRecorder, blocks of {args.block}): {t_write:.3f} s")
        print(f"  read_run:                                  {t_read:.3f} s")
        print(f"  decode all messages, mcap_ros2:            {t_mcap:.3f} s")
        print(f"  decode all messages, rosbags:              {t_rosbags:.3f} s  "
              f"(mcap_ros2 / rosbags = {t_mcap / t_rosbags:.1f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
