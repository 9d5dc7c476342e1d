"""The evaluation wing: episodes, the run's evaluator and its workers, videos, baselines."""
