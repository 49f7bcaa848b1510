"""ropetrick for Python: the fluid rope trick's printing task as a Gymnasium environment.

A nozzle held centimetres above a plate pours a viscous thread that coils as it lands; the task
is to move the nozzle so that the deposit lays a target curve. This package binds ropetrick's
validated viscous-thread simulator (Rust, no libtorch) and registers the environment
``ropetrick/Printing-v0`` on import::

    import gymnasium as gym
    import ropetrick

    env = gym.make("ropetrick/Printing-v0", spec={"target": {"preset": "sine"}})
    obs, info = env.reset(seed=0)

``spec`` is the job spec the ropetrick service takes (``POST /api/jobs``): target, fit,
configuration, fluid, nozzle and ``training.observation`` / ``action`` / ``base``. A bad spec
raises ``ValueError`` whose message starts with the field it names.

Also: :func:`simulate` (the ``ropetrick simulate`` CONFIG → RESULT), :func:`load_target`,
:func:`metrics`, and the hand-written controllers as policies (:class:`BaselinePolicy`).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import gymnasium

from . import _ropetrick
from .env import PrintingEnv
from .baselines import BASELINES, BaselinePolicy

__all__ = [
    "BASELINES",
    "BaselinePolicy",
    "PrintingEnv",
    "load_target",
    "metrics",
    "simulate",
]

ENV_ID = "ropetrick/Printing-v0"


def simulate(config: dict[str, Any] | str) -> dict[str, Any]:
    """Runs the simulator on a CONFIG (as ``ropetrick simulate --config``); returns RESULT."""
    text = config if isinstance(config, str) else json.dumps(config)
    return json.loads(_ropetrick.simulate(text))


def load_target(
    source: str | Path | bytes, file_name: str | None = None, fit_width_m: float | None = None
) -> dict[str, Any]:
    """Reads a target (an SVG, a CSV with x_m,y_m or x_mm,y_mm, a points JSON or a preset
    JSON) and returns it normalised, as ``ropetrick target`` writes it.

    ``source`` is a path, or the file's bytes with ``file_name`` telling its kind.
    """
    if isinstance(source, (str, Path)):
        path = Path(source)
        data = path.read_bytes()
        file_name = file_name or path.name
    else:
        data = bytes(source)
        if file_name is None:
            raise ValueError("file_name: needed with bytes (it tells SVG, CSV and JSON apart)")
    return json.loads(_ropetrick.load_target(data, file_name, fit_width_m))


def metrics(
    target: Any, printed: Any, options: dict[str, Any] | None = None
) -> dict[str, Any]:
    """Every metric of ``printed`` against ``target`` (sequences of [x_m, y_m]); ``options``
    are the metrics options (coherence segment, height_m and print_time_s for v*, ...)."""
    as_pairs = lambda points: [[float(p[0]), float(p[1])] for p in points]  # noqa: E731
    return json.loads(
        _ropetrick.metrics(as_pairs(target), as_pairs(printed), json.dumps(options or {}))
    )


if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="ropetrick.env:PrintingEnv")
