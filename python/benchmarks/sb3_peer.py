"""Stable-Baselines3's SAC and PPO beside ropetrick's V-RACER on the same task, at equal
environment steps (BENCHMARKS.md "V-RACER beside SB3").

    .venv/bin/pip install stable-baselines3==2.9.2
    .venv/bin/python python/benchmarks/sb3_peer.py [--tasks sine-residual,...] [--seeds 0,1,2]
        [--episodes 300] [--episodes-absolute 100] [--out target/sb3-peer]

Protocol, for each task and seed:
1. V-RACER: `ropetrick train` on the task's job spec (`algorithm: vracer`, base
   `follow-tangent`, `episodes` episodes, the seed). Its environment steps are the sum of its
   episodes' lengths in `result.json`'s reward curve; its result is the kept policy's
   deterministic whole print (kept by composite score at evaluations every 10 episodes).
2. SAC and PPO (SB3 defaults, `torch.set_num_threads(1)`): the same environment
   (ropetrick/Printing-v0 on the same spec), the same episode schedule (on the residual task a
   training window per episode, every fifth a whole print, as V-RACER's), the same number of
   environment steps; a deterministic whole print every 10 episodes, the best composite kept.
Reported: mean deviation, Hausdorff, curvature error ε and composite score of the kept print,
environment steps, wall time. One table row per learner, task and seed, also as CSV.
"""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import ropetrick  # noqa: F401  (registers the environment)

ROOT = Path(__file__).resolve().parents[2]


def figure_eight() -> list[list[float]]:
    a = 0.015
    t = np.pi / 2 + 2 * np.pi * np.arange(401) / 400
    d = 1 + np.sin(t) ** 2
    return np.stack([a * np.cos(t) / d, a * np.sin(t) * np.cos(t) / d], axis=1).tolist()


def spec(target, action: str, seed: int, episodes: int) -> dict:
    return {
        "target": target,
        "nozzle": {"height_m": 0.05},
        "training": {"algorithm": "vracer", "action": action, "base": "follow-tangent",
                     "episodes": episodes, "seed": seed, "eval_every": 10},
    }


TASKS = {
    "sine-residual": ({"preset": "sine"}, "residual"),
    "sine-absolute": ({"preset": "sine"}, "absolute"),
    "eight-residual": ({"points_m": figure_eight()}, "residual"),
}


def scores(metrics) -> dict:
    keys = ("mean_deviation_m", "hausdorff_m", "curvature_error", "composite_score_m")
    return {k: (float("inf") if metrics is None or metrics.get(k) is None else metrics[k])
            for k in keys}


def vracer(job: dict, out: Path) -> tuple[dict, int, float]:
    out.mkdir(parents=True, exist_ok=True)
    (out / "job.json").write_text(json.dumps(job))
    started = time.perf_counter()
    subprocess.run([str(ROOT / "scripts" / "ropetrick"), "train", "--spec", str(out / "job.json"),
                    "--out", str(out), "--torch-threads", "1"], check=True,
                   stderr=subprocess.DEVNULL)
    wall = time.perf_counter() - started
    result = json.loads((out / "result.json").read_text())
    steps = sum(r["length_steps"] for r in result["reward_curve"] if r.get("phase") == "vracer")
    return scores(result["policy"]["metrics"]), steps, wall


class Schedule(gym.Wrapper):
    """V-RACER's episode schedule: on the residual task episode k is training window k, every
    fifth a whole print; on the absolute task every episode is a whole print."""

    def __init__(self, env):
        super().__init__(env)
        self.episode = 0

    def reset(self, **kwargs):
        k = self.episode
        self.episode += 1
        if self.env.unwrapped.task.residual and k % 5 != 4:
            kwargs["options"] = {"window": k}
        return self.env.reset(**kwargs)


def evaluate(model, job) -> dict:
    env = gym.make("ropetrick/Printing-v0", spec=job)
    obs, _ = env.reset(seed=0)
    while True:
        action, _ = model.predict(obs, deterministic=True)
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            return scores(dict(info["metrics"]))


def sb3(learner: str, job: dict, steps: int, seed: int) -> tuple[dict, int, float]:
    import torch
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.callbacks import BaseCallback

    torch.set_num_threads(1)
    env = Schedule(gym.make("ropetrick/Printing-v0", spec=job))
    best = {"composite_score_m": float("inf")}

    class KeepBest(BaseCallback):
        def _on_step(self) -> bool:
            nonlocal best
            done = self.locals.get("dones")
            if done is not None and done[0] and env.episode % 10 == 0:
                found = evaluate(self.model, job)
                if found["composite_score_m"] < best["composite_score_m"]:
                    best = found
            return True

    model = (SAC if learner == "sac" else PPO)("MlpPolicy", env, seed=seed, verbose=0)
    started = time.perf_counter()
    model.learn(total_timesteps=steps, callback=KeepBest())
    final = evaluate(model, job)
    if final["composite_score_m"] < best["composite_score_m"]:
        best = final
    return best, int(model.num_timesteps), time.perf_counter() - started


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--tasks", default=",".join(TASKS))
    parser.add_argument("--seeds", default="0,1,2")
    parser.add_argument("--episodes", type=int, default=300)
    parser.add_argument("--episodes-absolute", type=int, default=None,
                        help="episodes on the absolute task (whole prints, ~5x the steps of a "
                             "residual task's schedule); default: --episodes")
    parser.add_argument("--learners", default="vracer,sac,ppo")
    parser.add_argument("--out", default=str(ROOT / "target" / "sb3-peer"))
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    print("| task | seed | learner | env steps | mean dev (mm) | Hausdorff (mm) | ε | composite (mm) | wall (s) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name in args.tasks.split(","):
        target, action = TASKS[name]
        for seed in (int(s) for s in args.seeds.split(",")):
            episodes = args.episodes_absolute if action == "absolute" and args.episodes_absolute else args.episodes
            job = spec(target, action, seed, episodes)
            found, steps, wall = vracer(job, out / f"{name}-{seed}-vracer")
            results = [("vracer", found, steps, wall)]
            for learner in (x for x in args.learners.split(",") if x != "vracer"):
                results.append((learner, *sb3(learner, job, steps, seed)))
            for learner, found, used, wall in results:
                row = {"task": name, "seed": seed, "learner": learner, "env_steps": used,
                       **found, "wall_s": wall}
                rows.append(row)
                print(f"| {name} | {seed} | {learner} | {used} | {found['mean_deviation_m'] * 1e3:.3f} | "
                      f"{found['hausdorff_m'] * 1e3:.3f} | {found['curvature_error']:.3f} | "
                      f"{found['composite_score_m'] * 1e3:.3f} | {wall:.0f} |", flush=True)
    with open(out / "sb3_peer.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


if __name__ == "__main__":
    main()
