"""Run ``train`` from a JSON config in a subprocess (for the kill -9 tests)."""

import json
import sys

from pisac_bench.harness.config import RunConfig
from pisac_bench.harness.train import train

if __name__ == "__main__":
    config = RunConfig(**json.loads(sys.argv[1]))
    train(config, sys.argv[2], progress=False)
