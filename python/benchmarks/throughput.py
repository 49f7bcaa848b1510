"""Steps per second of ropetrick/Printing-v0 from Python against the same environment stepped
in Rust (``Task.run_constant``: the same steps with no Python between them), in one process.

    .venv/bin/python python/benchmarks/throughput.py [--steps N] [--repeats R]

Prints, for the absolute task (8 cm line) and the residual task (the sine preset on
follow-tangent), the
Rust rate, the raw binding's rate (``Task.step``) and the Gymnasium wrapper's (``env.step``,
numpy in and out, info dict), each the best of R runs of N steps.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import ropetrick  # noqa: F401  (registers the environment)

TASKS = {
    "absolute, line 8 cm at 5 cm": {
        "target": {"preset": "line"},
        "nozzle": {"height_m": 0.05},
        "training": {"action": "absolute"},
    },
    "residual, sine at 5 cm (follow-tangent base)": {
        "target": {"preset": "sine"},
        "nozzle": {"height_m": 0.05},
        "training": {"action": "residual", "base": "follow-tangent"},
    },
}


def best_rate(run, steps: int, repeats: int) -> float:
    best = 0.0
    for _ in range(repeats):
        started = time.perf_counter()
        run(steps)
        best = max(best, steps / (time.perf_counter() - started))
    return best


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    for name, spec in TASKS.items():
        env = gym.make("ropetrick/Printing-v0", spec=spec).unwrapped
        # Along +x at half the speed bound (absolute), or the base itself (residual).
        action = np.zeros(env.action_space.shape)
        if not env.task.residual:
            action[0] = 0.5 * env.action_space.high[0]

        def rust(n):
            env.task.run_constant(action.tolist(), n)

        def binding(n):
            env.task.reset()
            listed = action.tolist()
            for _ in range(n):
                _, _, terminated, truncated = env.task.step(listed)
                if terminated or truncated:
                    env.task.reset()

        def wrapper(n):
            env.reset(seed=0)
            for _ in range(n):
                _, _, terminated, truncated, _ = env.step(action)
                if terminated or truncated:
                    env.reset()

        rates = {f.__name__: best_rate(f, args.steps, args.repeats) for f in (rust, binding, wrapper)}
        print(
            f"{name}: Rust {rates['rust']:.0f} steps/s, binding {rates['binding']:.0f} "
            f"({rates['binding'] / rates['rust']:.2f}x), Gymnasium wrapper {rates['wrapper']:.0f} "
            f"({rates['wrapper'] / rates['rust']:.2f}x)"
        )


if __name__ == "__main__":
    main()
