"""Raw dm_control, used as the independent oracle for the wrappers."""

import numpy as np
from dm_control import suite


def load_raw(task: str, seed: int):
    domain, name = task.split("-", 1)
    return suite.load(domain, name, task_kwargs={"random": seed})


def flatten_in_suite_order(observation) -> np.ndarray:
    """The observation dict flattened in its own (insertion) order, written independently."""
    out = []
    for key in observation:
        out.extend(np.atleast_1d(np.asarray(observation[key])).reshape(-1).tolist())
    return np.array(out, dtype=np.float32)


def random_actions(raw_env, count: int, seed: int) -> np.ndarray:
    spec = raw_env.action_spec()
    rng = np.random.default_rng(seed)
    return rng.uniform(spec.minimum, spec.maximum, size=(count,) + spec.shape).astype(np.float32)
