"""``ropetrick/Printing-v0``: the printing task of a job spec as a Gymnasium environment."""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from . import _ropetrick


class PrintingEnv(gymnasium.Env):
    """The printing task of one job spec (the JSON the ropetrick service takes).

    Building it stabilises the thread once (it coils, then the nozzle leads in along +x until
    the trace is straight); every episode restarts from that state, so the physics has no
    randomness and ``reset(seed=...)`` only seeds ``np_random``.

    - Actions (float64 ``Box``): with ``training.action: "absolute"`` the nozzle's velocities
      (m/s, rad/s) on the spec's degrees of freedom ``task.dof``, within their bounds; with
      ``"residual"`` (the service's default) the normal-offset rate (m/s) and progress-rate
      correction of the base controller's reference point (and vz with the vz degree of
      freedom): the zero action lays the base's print exactly. ``training.base``
      (``"refine"`` by default, else ``"follow-tangent"``) picks the base; ``refine`` runs
      when the environment is built, as long as a job's refine phase.
    - Observations (float64 ``Box``): ``training.observation`` (``paper``, ``rich`` or
      ``contact``; by default ``contact`` for the residual action, ``paper`` for the absolute).
    - Reward: the task's (the paper's arc-length reward, plus the contouring term on the
      residual task). ``terminated``: the nozzle left its height range or the simulator
      failed; ``truncated``: the target printed to its end, or the time allowed ran out.
    - ``info``: ``printed_length_m``, ``latest_printed_m`` (where the thread last landed) and
      ``episode_time_s`` every step; at the episode's end also ``metrics``, every metric of the
      print against the target (``composite_score_m`` among them), computed when first read.
    - ``reset(options={"window": k})`` on the residual task starts V-RACER's k-th training
      window (two seconds from a state of the base's print) instead of the whole print.
    - ``render_mode="rgb_array"``: target (grey) and print (red) to scale.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, spec: dict[str, Any] | str | None = None, render_mode: str | None = None):
        if spec is None:
            raise ValueError("spec: a job spec is needed, e.g. {'target': {'preset': 'line'}}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode: `{render_mode}` is not one of rgb_array")
        text = spec if isinstance(spec, str) else json.dumps(spec)
        self.task = _ropetrick.Task(text)
        self.spec_json = self.task.spec_json
        self.render_mode = render_mode
        low, high = (np.array(b, dtype=np.float64) for b in zip(*self.task.action_bounds))
        self.action_space = spaces.Box(low=low, high=high, dtype=np.float64)
        self.observation_space = spaces.Box(
            low=-np.inf, high=np.inf, shape=(self.task.obs_dim,), dtype=np.float64
        )

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        window = (options or {}).get("window")
        obs = self.task.reset(None if window is None else int(window))
        return np.asarray(obs, dtype=np.float64), self._info(False)

    def step(self, action):
        action = np.asarray(action, dtype=np.float64)
        if action.shape != self.action_space.shape:
            action = action.reshape(-1)
            if action.shape != self.action_space.shape:
                raise ValueError(
                    f"action: {action.size} values for {self.action_space.shape[0]} components"
                )
        obs, reward, terminated, truncated, (length, latest, time_s) = self.task.step_info(
            action.tolist()
        )
        info: dict[str, Any] = {
            "printed_length_m": length,
            "latest_printed_m": latest,
            "episode_time_s": time_s,
        }
        if terminated or truncated:
            info.update(self._end_info())
        return np.array(obs), reward, terminated, truncated, info

    def _info(self, ended: bool) -> dict[str, Any]:
        info: dict[str, Any] = {
            "printed_length_m": self.task.printed_length_m,
            "latest_printed_m": self.task.latest_printed(),
            "episode_time_s": self.task.episode_time_s,
        }
        if ended:
            info.update(self._end_info())
        return info

    def _end_info(self) -> dict[str, Any]:
        return {"metrics": EpisodeMetrics(self.task.finished_print())}

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        return draw_to_scale(self.task.target(), self.task.printed())

    def __reduce__(self):
        # The Rust task does not pickle; rebuilding it from the spec is deterministic.
        return (self.__class__, (self.spec_json, self.render_mode))


class EpisodeMetrics(Mapping):
    """The metrics of an episode's print against the target (``mean_deviation_m``,
    ``hausdorff_m``, ``curvature_error``, ``composite_score_m``, ...), computed from the print
    kept at the episode's end the first time a key is read: scoring costs milliseconds, and a
    learner that never looks should not pay for it. Empty when too little was printed to
    compare. ``dict(info["metrics"])`` gives a plain dict."""

    def __init__(self, finished_print):
        self._print = finished_print
        self._values: dict[str, Any] | None = None

    def _load(self) -> dict[str, Any]:
        if self._values is None:
            try:
                self._values = json.loads(self._print.metrics_json())
            except ValueError:
                self._values = {}
        return self._values

    def __getitem__(self, key: str) -> Any:
        return self._load()[key]

    def __iter__(self):
        return iter(self._load())

    def __len__(self) -> int:
        return len(self._load())

    def __repr__(self) -> str:
        return f"EpisodeMetrics({self._load()!r})"

    def __deepcopy__(self, memo):
        # The kept print is immutable: a copy shares it and stays lazy (SB3 deep-copies infos).
        copied = EpisodeMetrics(self._print)
        copied._values = None if self._values is None else dict(self._values)
        return copied

    def __reduce__(self):
        # Across processes (SubprocVecEnv, AsyncVectorEnv) the values travel as a plain dict.
        return (dict, (dict(self._load()),))


def draw_to_scale(target, printed, size_px: int = 400, margin_px: int = 10) -> np.ndarray:
    """An RGB image of the target (grey) and the print (red), one scale for both axes."""
    image = np.full((size_px, size_px, 3), 255, dtype=np.uint8)
    curves = [np.asarray(c, dtype=np.float64).reshape(-1, 2) for c in (target, printed)]
    points = np.concatenate([c for c in curves if len(c)], axis=0)
    lo, hi = points.min(axis=0), points.max(axis=0)
    scale = (size_px - 2 * margin_px) / max(float((hi - lo).max()), 1e-9)
    for curve, colour in zip(curves, ((150, 150, 150), (220, 30, 30))):
        if len(curve) == 0:
            continue
        if len(curve) == 1:
            curve = np.repeat(curve, 2, axis=0)
        for a, b in zip(curve[:-1], curve[1:]):
            n = max(2, int(np.ceil(np.abs(b - a).max() * scale)) + 1)
            t = np.linspace(0.0, 1.0, n)[:, None]
            xy = (a + (b - a) * t - lo) * scale + margin_px
            cols = np.clip(xy[:, 0].round().astype(int), 0, size_px - 1)
            rows = np.clip((size_px - 1 - xy[:, 1]).round().astype(int), 0, size_px - 1)
            image[rows, cols] = colour
    return image
