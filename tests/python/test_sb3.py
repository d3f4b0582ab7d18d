"""The stable-baselines3 side: SB3's env checker on the single environment, the SB3 ``VecEnv``
contract of :class:`valveless.sb3.VecEnv` (against single environments with the same seeds),
SB3's wrappers, and a short PPO run."""

from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.env_checker import check_env
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

import valveless
from valveless import InvalidInputError, SingleRodEnv
from valveless.sb3 import VecEnv

from conftest import short_scenario

#: Periods of the 1 s scenario of these tests (50 Hz).
SHORT_STEPS = 50

# The networks are tiny: a second torch thread only contends with the batch's worker threads (on a
# busy 2-core machine a PPO update took 10× longer with two).
torch.set_num_threads(1)


# ---------------------------------------------------------------------------- SB3's checker


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"valve_actions": True},
        {"pump_action": "displacement", "preview_steps": 0},
        {"render_mode": "rgb_array"},
    ],
)
@pytest.mark.parametrize("unwrapped", [False, True], ids=["make", "unwrapped"])
def test_sb3_check_env_passes_without_any_warning(kwargs, unwrapped):
    env = gymnasium.make(valveless.ENV_ID, **kwargs)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped if unwrapped else env, warn=True)
    assert [str(w.message) for w in caught] == []


# ---------------------------------------------------------------------------- VecEnv contract


def policy_actions(num_envs: int, steps: int) -> np.ndarray:
    """Per environment i: i % 3 == 0 holds the pump at zero (the episode runs to its duration:
    truncated), 1 drives it fully out (the rod hits the end stop: terminated), 2 acts at
    random."""
    rng = np.random.default_rng(7)
    actions = rng.uniform(-1, 1, size=(steps, num_envs, 1)).astype(np.float32)
    actions[:, 0::3] = 0.0
    actions[:, 1::3] = 1.0
    return actions


def test_steps_equal_single_envs_with_the_same_seeds_and_end_with_sb3_infos():
    num_envs, steps, seed = 8, 130, 11
    actions = policy_actions(num_envs, steps)
    venv = VecEnv(num_envs, scenario=short_scenario(1.0), num_threads=2)
    assert venv.seed(seed) == [seed + i for i in range(num_envs)]
    obs = venv.reset()
    singles = [SingleRodEnv(scenario=short_scenario(1.0)) for _ in range(num_envs)]
    single_obs = [env.reset(seed=seed + i)[0] for i, env in enumerate(singles)]
    np.testing.assert_array_equal(obs, np.stack(single_obs))
    ended = {"terminated": 0, "truncated": 0}
    for k in range(steps):
        obs, rewards, dones, infos = venv.step(actions[k])
        assert obs.dtype == np.float32 and rewards.dtype == np.float32 and dones.dtype == bool
        assert len(infos) == num_envs
        for i, env in enumerate(singles):
            o, r, terminated, truncated, _ = env.step(actions[k, i])
            assert rewards[i] == np.float32(r), f"env {i} step {k}"
            assert dones[i] == (terminated or truncated), f"env {i} step {k}"
            if terminated or truncated:
                np.testing.assert_array_equal(
                    infos[i]["terminal_observation"], o, err_msg=f"env {i} step {k}"
                )
                assert infos[i]["TimeLimit.truncated"] == (truncated and not terminated)
                ended["terminated" if terminated else "truncated"] += 1
                o, _ = env.reset()  # continues the seed stream, as the batch's autoreset does
            else:
                assert infos[i] == {}, f"env {i} step {k}"
            np.testing.assert_array_equal(obs[i], o, err_msg=f"env {i} step {k}")
    # Both kinds of episode end were compared, several times each.
    assert ended["terminated"] >= 3 and ended["truncated"] >= 3, ended


def test_time_limit_truncated_is_set_only_when_the_duration_ends_the_episode():
    venv = VecEnv(2, seed=0, scenario=short_scenario(1.0))
    venv.reset()
    ends: list[tuple[int, int, bool]] = []
    for k in range(SHORT_STEPS):
        # env 0 holds still until the duration; env 1 runs into the end stop (and again after
        # its autoreset).
        _, _, dones, infos = venv.step(np.array([[0.0], [1.0]], np.float32))
        ends += [(k, i, infos[i]["TimeLimit.truncated"]) for i in np.flatnonzero(dones)]
    assert ends[-1] == (SHORT_STEPS - 1, 0, True)
    assert [e for e in ends if e[1] == 0] == [ends[-1]]
    assert ends[0][0] < SHORT_STEPS - 1 and ends[0][1:] == (1, False)


def rollout(venv: VecEnv, steps: int) -> np.ndarray:
    actions = policy_actions(venv.num_envs, steps)
    return np.stack([venv.reset(), *(venv.step(a)[0] for a in actions)])


def test_seeds_are_reproducible_follow_seed_plus_index_and_differ_between_seeds():
    a, b, c = (VecEnv(3, scenario=short_scenario(1.0)) for _ in range(3))
    a.seed(5)
    b.seed(5)
    c.seed(6)
    ra, rb, rc = rollout(a, 80), rollout(b, 80), rollout(c, 80)
    np.testing.assert_array_equal(ra, rb)
    assert not np.array_equal(ra[:, 0], rc[:, 0])
    # Environment i gets seed + i: env 1 of seed 5 plays what env 0 of seed 6 plays. (Env 2
    # of `a` and env 1 of `c` got different actions.)
    np.testing.assert_array_equal(
        VecEnv(1, seed=6, scenario=short_scenario(1.0)).reset()[0], ra[0, 1]
    )
    # The constructor's seed is seed() before the first reset.
    np.testing.assert_array_equal(rollout(VecEnv(3, seed=5, scenario=short_scenario(1.0)), 80), ra)


def test_seeds_apply_to_one_reset_only_and_unseeded_envs_are_random():
    venv = VecEnv(2, seed=3)
    first = venv.reset()
    np.testing.assert_array_equal(VecEnv(2, seed=3).reset(), first)
    first_episode_seed = venv.get_attr("episode", 0)[0]["seed"]
    venv.reset()  # no seed set since: the seed stream continues
    assert venv.get_attr("episode", 0)[0]["seed"] != first_episode_seed
    unseeded = [VecEnv(1).reset() for _ in range(2)]
    assert not np.array_equal(unseeded[0], unseeded[1])


def test_get_attr_set_attr_env_method_and_env_is_wrapped_answer_like_single_envs():
    venv = VecEnv(3, seed=0, scenario=short_scenario(1.0))
    single = gymnasium.make(valveless.ENV_ID, scenario=short_scenario(1.0)).unwrapped
    venv.reset()
    assert venv.get_attr("render_mode") == [None] * 3
    assert venv.get_attr("observation_names", indices=[0]) == [single.observation_names]
    assert venv.get_attr("observation_units", indices=2) == [single.observation_units]
    assert venv.get_attr("observation_space")[0] == single.observation_space
    assert venv.env_method("get_wrapper_attr", "max_episode_steps") == [SHORT_STEPS] * 3
    assert venv.get_attr("control_period_s") == [single.control_period_s] * 3
    seeds = [episode["seed"] for episode in venv.get_attr("episode")]
    assert len(set(seeds)) == 3
    assert venv.has_attr("max_episode_steps") and not venv.has_attr("no_such_attribute")
    with pytest.raises(AttributeError):
        venv.env_method("no_such_method")
    venv.set_attr("note", "checked", indices=[1])
    assert venv.get_attr("note", indices=1) == ["checked"]
    assert not venv.has_attr("note")  # only environment 1 has it
    with pytest.raises(AttributeError, match="read-only"):
        venv.set_attr("observation_names", [])
    assert venv.env_is_wrapped(Monitor) == [False] * 3
    assert venv.env_is_wrapped(gymnasium.wrappers.TimeLimit, indices=[0, 2]) == [False] * 2


def test_render_tiles_the_single_env_frames():
    venv = VecEnv(2, seed=4, scenario=short_scenario(1.0), render_mode="rgb_array")
    assert venv.render_mode == "rgb_array" and venv.metadata["render_modes"] == [
        "human",
        "rgb_array",
    ]
    singles = [
        SingleRodEnv(scenario=short_scenario(1.0), render_mode="rgb_array") for _ in range(2)
    ]
    venv.reset()
    for i, env in enumerate(singles):
        env.reset(seed=4 + i)
    for _ in range(SHORT_STEPS + 5):  # across the autoreset of env 0
        a = np.array([[0.3], [-0.2]], np.float32)
        venv.step(a)
        for i, env in enumerate(singles):
            _, _, terminated, truncated, _ = env.step(a[i])
            if terminated or truncated:
                env.reset()
    frames = venv.env_method("render")
    for frame, env in zip(frames, singles, strict=True):
        np.testing.assert_array_equal(frame, env.render())
    tiled = venv.render()
    assert tiled.dtype == np.uint8 and tiled.shape[2] == 3
    assert tiled.shape[0] * tiled.shape[1] == 2 * frames[0].shape[0] * frames[0].shape[1]
    assert VecEnv(1).get_images() == [None]


def test_bad_input_raises_a_clear_error():
    venv = VecEnv(2, seed=0)
    venv.reset()
    with pytest.raises(InvalidInputError, match="actions"):
        venv.step(np.zeros((3, 1), np.float32))
    with pytest.raises(InvalidInputError, match="NaN|nan|finite"):
        venv.step(np.array([[0.0], [np.nan]], np.float32))
    venv.set_options({"mass_kg": 20.0})
    with pytest.raises(ValueError, match="mass_kg"):
        venv.reset()
    with pytest.raises(TypeError, match="no_such_option"):
        VecEnv(2, no_such_option=1)
    with pytest.raises(ValueError, match="env_config: unknown option"):
        VecEnv(2, {"no_such_option": 1})
    with pytest.raises(ValueError, match="render_mode"):
        VecEnv(2, render_mode="human")
    venv.close()
    venv.close()  # idempotent


# ---------------------------------------------------------------------------- SB3 wrappers and PPO


def test_vec_normalize_over_vec_monitor_steps_and_reports_episodes():
    raw = VecEnv(4, seed=2, scenario=short_scenario(1.0))
    venv = VecNormalize(VecMonitor(raw))
    obs = venv.reset()
    assert obs.shape == (4, raw.observation_space.shape[0])
    rng = np.random.default_rng(0)
    episodes = []
    for _ in range(2 * SHORT_STEPS + 10):
        obs, rewards, dones, infos = venv.step(rng.uniform(-0.3, 0.3, (4, 1)).astype(np.float32))
        assert np.isfinite(obs).all() and np.isfinite(rewards).all()
        assert np.abs(obs).max() <= venv.clip_obs
        episodes += [info["episode"] for info, done in zip(infos, dones, strict=True) if done]
    assert episodes and all(1 <= e["l"] <= SHORT_STEPS for e in episodes)
    assert any(e["l"] == SHORT_STEPS for e in episodes)
    # VecNormalize's statistics moved away from their initial values.
    assert not np.allclose(venv.obs_rms.mean, 0.0)


def test_ppo_learns_on_the_rust_batch_and_predicts_valid_actions():
    venv = VecEnv(4, seed=0, scenario=short_scenario(1.0))
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=64, n_epochs=2, seed=0, device="cpu")
    model.learn(total_timesteps=512)
    assert model.num_timesteps >= 512
    obs = venv.reset()
    actions, _ = model.predict(obs, deterministic=True)
    assert actions.shape == (4, 1)
    assert venv.action_space.contains(actions[0].astype(np.float32))
    assert np.all(np.abs(actions) <= 1.0)
    again, _ = model.predict(obs, deterministic=True)
    np.testing.assert_array_equal(actions, again)
    venv.step(actions)


def test_ended_episodes_report_their_final_info_and_safety_event():
    # Full extension ends every episode by a safety event; the info of the ended step names it
    # (true state and events of the final period), as SB3's DummyVecEnv returns the final info.
    import valveless.sb3

    env = valveless.sb3.VecEnv(num_envs=2)
    env.seed(3)
    env.reset()
    for _ in range(500):
        _, _, dones, infos = env.step(np.ones((2, 1), dtype=np.float32))
        if dones[0]:
            info = infos[0]
            assert "terminal_observation" in info and info["TimeLimit.truncated"] is False
            assert any(info["safety_events"].values()), info["safety_events"]
            assert info["reward_terms"]["safety"] > 0
            assert info["position_m"] > 0.45, "the rod is at the upper end stop, not reset"
            break
    else:
        raise AssertionError("full extension never ended the episode")
    env.close()


def test_step_infos_are_opt_in_and_equal_the_single_envs_infos():
    venv = VecEnv(num_envs=2, seed=7, step_infos=True, scenario=short_scenario(1.0))
    singles = [SingleRodEnv(scenario=short_scenario(1.0)) for _ in range(2)]
    venv.reset()
    for i, env in enumerate(singles):
        env.reset(seed=7 + i)
    actions = np.array([[0.2], [-0.1]], np.float32)
    _, _, _, infos = venv.step(actions)
    for i, env in enumerate(singles):
        info = env.step(actions[i])[4]
        assert infos[i]["position_m"] == info["position_m"]
        assert infos[i]["reward_terms"] == info["reward_terms"]
    quiet = VecEnv(num_envs=2, seed=7, scenario=short_scenario(1.0))
    quiet.reset()
    assert quiet.step(actions)[3] == [{}, {}], "without step_infos only ended episodes carry one"
    with pytest.raises(ValueError, match="step_infos"):
        VecEnv(num_envs=1, step_infos="yes")
