"""ropetrick/Printing-v0 against Gymnasium's contract and against the Rust roll-outs."""

import copy
import json
import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import ropetrick


def rollout(env, actions):
    obs, _ = env.reset(seed=0)
    trajectory = [obs]
    rewards = []
    for action in actions:
        obs, reward, terminated, truncated, info = env.step(action)
        trajectory.append(obs)
        rewards.append(reward)
        if terminated or truncated:
            break
    return np.array(trajectory), np.array(rewards)


@pytest.mark.parametrize("spec_name", ["line_spec", "sine_spec"])
def test_gymnasium_check_env_passes(spec_name, request):
    env = gym.make("ropetrick/Printing-v0", spec=request.getfixturevalue(spec_name))
    check_env(env.unwrapped, skip_render_check=True)


def test_the_same_seed_and_actions_give_the_same_trajectory(sine_spec):
    rng = np.random.default_rng(3)
    env = gym.make("ropetrick/Printing-v0", spec=sine_spec)
    actions = [env.action_space.sample() * 0 + rng.uniform(-1, 1, env.action_space.shape)
               * env.action_space.high for _ in range(40)]
    first = rollout(env, actions)
    again = rollout(env, actions)
    other = rollout(gym.make("ropetrick/Printing-v0", spec=sine_spec), actions)
    for a, b in ((first, again), (first, other)):
        assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    # and different actions give a different trajectory (the test can fail)
    assert not np.array_equal(rollout(env, [-a for a in actions])[0], first[0])


@pytest.mark.parametrize("name", ropetrick.BASELINES)
def test_a_python_baseline_rollout_returns_what_the_rust_baseline_returns(line_spec, name):
    env = gym.make("ropetrick/Printing-v0", spec=line_spec)
    policy = ropetrick.BaselinePolicy(env, name)
    obs, _ = env.reset(seed=0)
    total, info = 0.0, {}
    while True:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        total += reward
        if terminated or truncated:
            break
    rust = env.unwrapped.task.run_baseline(name)
    assert abs(total - rust) <= 1e-12 * max(1.0, abs(rust)), (total, rust)
    assert info["metrics"]["mean_deviation_m"] >= 0.0
    # the job's own ranking: follow-lagged lays a line far closer than follow
    if name == "follow-lagged":
        assert info["metrics"]["mean_deviation_m"] < 1e-4


# None: the spec names no share, and the task's base is follow-tangent
@pytest.mark.parametrize(
    "share, baseline", [(None, "follow-tangent"), (0.0, "follow-lagged"), (1.0, "follow-tangent")]
)
def test_the_zero_residual_is_the_base_on_its_share_of_the_lag(sine_spec, share, baseline):
    spec = sine_spec
    if share is not None:
        spec = dict(sine_spec, training=dict(sine_spec["training"], base_lag_turn=share))
    env = gym.make("ropetrick/Printing-v0", spec=spec)
    env.reset(seed=0)
    zero = np.zeros(env.action_space.shape)
    while True:
        _, _, terminated, truncated, info = env.step(zero)
        if terminated or truncated:
            break
    absolute = dict(sine_spec, training={"action": "absolute"})
    base = gym.make("ropetrick/Printing-v0", spec=absolute).unwrapped
    base.task.run_baseline(baseline)
    rust = json.loads(base.task.metrics_json())
    for key in ("mean_deviation_m", "hausdorff_m", "curvature_error"):
        assert info["metrics"][key] == rust[key], (key, info["metrics"][key], rust[key])


def test_info_carries_the_print_and_the_episode_metrics(line_spec):
    env = gym.make("ropetrick/Printing-v0", spec=line_spec)
    env.reset(seed=0)
    for _ in range(20):
        _, _, _, _, info = env.step(env.action_space.high)
    assert info["printed_length_m"] > 0.0 and len(info["latest_printed_m"]) == 2
    assert "metrics" not in info
    while True:
        _, _, terminated, truncated, info = env.step(env.action_space.high)
        if terminated or truncated:
            break
    at_end = json.loads(env.unwrapped.task.metrics_json())
    # computed only when read, from the print kept at the end: a new episode does not change it
    env.reset(seed=0)
    env.step(env.action_space.high)
    copied = copy.deepcopy(info["metrics"])  # SB3 deep-copies infos
    pickled = pickle.loads(pickle.dumps(info["metrics"]))  # vector envs send them across
    metrics = dict(info["metrics"])
    assert dict(copied) == metrics and pickled == metrics
    assert {"mean_deviation_m", "hausdorff_m", "curvature_error", "composite_score_m"} <= set(metrics)
    assert metrics == at_end


def test_training_windows_exist_on_the_residual_task_only(sine_spec, line_spec):
    env = gym.make("ropetrick/Printing-v0", spec=sine_spec)
    whole, _ = env.reset(seed=0)
    window, _ = env.reset(seed=0, options={"window": 7})
    assert whole.shape == window.shape
    with pytest.raises(ValueError, match="^window"):
        gym.make("ropetrick/Printing-v0", spec=line_spec).reset(options={"window": 1})


def test_render_draws_target_and_print_to_scale(line_spec):
    env = gym.make("ropetrick/Printing-v0", spec=line_spec, render_mode="rgb_array")
    env.reset(seed=0)
    for _ in range(50):
        env.step(env.action_space.high * np.array([1.0, 0.0]))
    image = env.render()
    assert image.shape == (400, 400, 3) and image.dtype == np.uint8
    red = (image[..., 0] > 200) & (image[..., 1] < 80)
    grey = (image[..., 0] == 150) & (image[..., 1] == 150)
    assert red.any() and grey.any()


def test_pickle_and_copy_give_independent_environments(line_spec):
    env = gym.make("ropetrick/Printing-v0", spec=line_spec).unwrapped
    revived = pickle.loads(pickle.dumps(env))
    actions = [env.action_space.high] * 20
    assert np.array_equal(rollout(env, actions)[1], rollout(revived, actions)[1])
    twin = env.task.copy()
    env.task.reset()
    env.task.step([0.01, 0.0])
    assert twin.steps != env.task.steps or twin.printed_length_m != env.task.printed_length_m
    _ = copy.copy(env)


@pytest.mark.parametrize(
    "spec, field",
    [
        ({"target": {"preset": "nope"}}, "target"),
        ({"target": {"preset": "line"}, "nozzle": {"height_m": -1}}, "nozzle.height_m"),
        ({"target": {"preset": "line"}, "training": {"action": "sideways"}}, "training.action"),
        (
            {"target": {"preset": "line"}, "training": {"action": "absolute", "observation": "contact"}},
            "training.observation",
        ),
        ({"target": {"preset": "line"}, "bogus": 1}, "bogus"),
        ({"target": {"preset": "line"}, "training": {"base_lag_turn": 1.5}}, "training.base_lag_turn"),
        ({"target": {"points_m": [[0, 0], [0.5, 0]]}}, "target"),
    ],
)
def test_a_bad_spec_raises_value_error_naming_the_field(spec, field):
    with pytest.raises(ValueError) as error:
        ropetrick.PrintingEnv(spec)
    assert str(error.value).startswith(field) or f"`{field}`" in str(error.value), str(error.value)


def test_bad_actions_are_refused(line_spec):
    env = ropetrick.PrintingEnv(line_spec)
    env.reset()
    with pytest.raises(ValueError, match="^action"):
        env.step([0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="^action"):
        env.step([float("nan"), 0.0])
    # lists and float32 arrays are accepted (SB3 sends float32)
    env.step([0.01, 0.0])
    env.step(np.array([0.01, 0.0], dtype=np.float32))
