"""The run wing: a run's config, plan and wiring, the train loop, checkpoints, resume, sweeps."""
