"""The hand-written controllers every ropetrick job is compared with, as policies.

``follow`` traces the target at 0.5 cm/s (the printer without control); ``follow-lagged`` traces
it shifted ahead by the nozzle-to-contact lag measured in the lead-in, at the lead-in speed;
``follow-tangent`` holds the nozzle at a carrot on the target plus that lag rotated with the
target's tangent. They act on the absolute task (``training.action: "absolute"``); on the residual
task the zero action is the base controller itself.
"""

from __future__ import annotations

from typing import Any

import numpy as np

BASELINES = ("follow", "follow-lagged", "follow-tangent")


class BaselinePolicy:
    """``policy(obs) -> action`` for one baseline on ``env`` (a :class:`ropetrick.PrintingEnv`
    or a wrapper of one). The action is computed from the environment's state by the same Rust
    code a job's baseline roll-out runs, so a roll-out with it returns what the job reports."""

    def __init__(self, env: Any, name: str):
        if name not in BASELINES:
            raise ValueError(f"name: unknown baseline `{name}`: one of {', '.join(BASELINES)}")
        self.env = env.unwrapped
        self.name = name

    def __call__(self, observation: Any = None) -> np.ndarray:
        return np.asarray(self.env.task.baseline_action(self.name), dtype=np.float64)
