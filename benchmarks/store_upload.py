"""How long a pixel checkpoint takes to reach an object store, against the time between checkpoints.

Run (about a minute and 3 GB of memory; nothing else needed, the S3 endpoint is moto's server on
loopback, through s3fs as a run uses it)::

    .venv/bin/python benchmarks/store_upload.py [--frames-mb 270 2117]

For each size, a checkpoint directory as the harness writes it (``state.pt`` of 40 MB, the size of
a PI-SAC agent's weights and Adam moments; ``frames.npy`` of random frames; ``manifest.json``) is
pushed and committed by :class:`pisac_bench.harness.run.remote_run.RemoteSink` three times; the median
is printed beside the share of the time between two checkpoints (10k env steps: 2500 training
agent steps at the 1 agent step/s of the CPU pixel runs, about 2500 s) that it takes.
"""

from __future__ import annotations

import argparse
import logging
import os
import statistics
import tempfile
from pathlib import Path

import numpy as np

#: Seconds between two checkpoints of a CPU pixel run (10k env steps at about 1 agent step/s).
SECONDS_BETWEEN_CHECKPOINTS = 2500.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames-mb", type=float, nargs="+", default=[270.0])
    args = parser.parse_args()
    from moto.server import ThreadedMotoServer

    logging.getLogger("werkzeug").setLevel(logging.ERROR)
    server = ThreadedMotoServer(ip_address="127.0.0.1", port=0, verbose=False)
    server.start()
    host, port = server.get_host_and_port()
    os.environ.update(
        AWS_ENDPOINT_URL=f"http://{host}:{port}",
        AWS_ACCESS_KEY_ID="bench",
        AWS_SECRET_ACCESS_KEY="bench",
        AWS_DEFAULT_REGION="us-east-1",
    )
    import fsspec

    from pisac_bench.harness.records.store import RemoteStore
    from pisac_bench.harness.run.remote_run import RemoteSink

    fsspec.filesystem("s3").mkdir("bench")
    rng = np.random.default_rng(0)
    print("| frames.npy | upload + commit (median of 3) | MB/s | share of 2500 s between checkpoints |")
    print("| --- | --- | --- | --- |")
    for i, megabytes in enumerate(args.frames_mb):
        with tempfile.TemporaryDirectory() as tmp:
            checkpoint = Path(tmp) / "checkpoint"
            checkpoint.mkdir()
            (checkpoint / "state.pt").write_bytes(rng.bytes(40 * 10**6))
            np.save(checkpoint / "frames.npy", rng.integers(0, 256, int(megabytes * 1e6), np.uint8))
            (checkpoint / "manifest.json").write_text("{}")
            store = RemoteStore(f"s3://bench/run{i}")
            sink = RemoteSink(store, Path(tmp), 0)
            for _ in range(3):
                sink.push_checkpoint(checkpoint)
            seconds = statistics.median(sink.upload_s)
            total_mb = sum(p.stat().st_size for p in checkpoint.iterdir()) / 1e6
            print(
                f"| {megabytes:.0f} MB | {seconds:.1f} s | {total_mb / seconds:.0f} | "
                f"{100 * seconds / SECONDS_BETWEEN_CHECKPOINTS:.2f} % |"
            )
            store.delete("")
    server.stop()


if __name__ == "__main__":
    main()
