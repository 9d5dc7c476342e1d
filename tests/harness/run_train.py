"""Run ``train`` from a JSON config in a subprocess (for the kill -9 tests).

    python run_train.py CONFIG_JSON RUN_DIR [fake]

With ``fake``, the envs are those of tests/fakes.py.
"""

import json
import sys

from pisac_bench.harness.run.config import RunConfig
from pisac_bench.harness.run.train import train

if __name__ == "__main__":
    config = RunConfig(**json.loads(sys.argv[1]))
    factory = None
    if sys.argv[3:] == ["fake"]:
        from tests.fakes import make_fake_env

        factory = make_fake_env
    train(config, sys.argv[2], progress=False, env_factory=factory)
