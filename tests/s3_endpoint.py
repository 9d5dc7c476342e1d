"""A real S3 endpoint on loopback for the tests: moto's server, with its endpoint and test
credentials in the standard variables (``AWS_ENDPOINT_URL``...) for as long as it runs."""

from __future__ import annotations

import contextlib
import logging
import os
from collections.abc import Iterator


@contextlib.contextmanager
def s3_endpoint(*buckets: str) -> Iterator[dict[str, str]]:
    """Start the server on a free port, create ``buckets``; yields the variables it set."""
    from moto.server import ThreadedMotoServer

    logging.getLogger("werkzeug").setLevel(logging.ERROR)  # no line per request
    server = ThreadedMotoServer(ip_address="127.0.0.1", port=0, verbose=False)
    server.start()
    host, port = server.get_host_and_port()
    variables = {
        "AWS_ENDPOINT_URL": f"http://{host}:{port}",
        "AWS_ACCESS_KEY_ID": "testing",
        "AWS_SECRET_ACCESS_KEY": "testing",
        "AWS_DEFAULT_REGION": "us-east-1",
    }
    saved = {key: os.environ.get(key) for key in variables}
    os.environ.update(variables)
    try:
        import fsspec

        fs = fsspec.filesystem("s3")
        for bucket in buckets:
            fs.mkdir(bucket)
        yield variables
    finally:
        server.stop()
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
