"""The Rust-batched vector environment: gymnasium's vector API, equality with single
environments env by env, thread-count determinism, seeds, bad input and fork safety."""

from __future__ import annotations

import os
import pickle
import time

import gymnasium
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, VectorEnv

import valveless
from valveless import SingleRodEnv, SingleRodVectorEnv
from valveless._core import PARALLEL_MIN_BATCH, VecTask

from conftest import short_scenario


def actions_for(step, num_envs, size=1):
    """A deterministic action pattern that ends some episodes by a safety event."""
    k = np.arange(num_envs)[:, None] + np.arange(size)[None, :]
    return np.clip(1.3 * np.sin(0.21 * step + 0.9 * k), -1, 1).astype(np.float32)


def flat(info, prefix=""):
    """A nested (vector) info dict as {dotted key: value}, masks left out."""
    out = {}
    for key, value in info.items():
        if key.startswith("_"):
            continue
        if isinstance(value, dict):
            out.update(flat(value, f"{prefix}{key}."))
        else:
            out[prefix + key] = value
    return out


def test_make_vec_returns_the_rust_batched_vector_env():
    envs = gymnasium.make_vec(valveless.ENV_ID, num_envs=3, vectorization_mode="vector_entry_point")
    assert isinstance(envs, SingleRodVectorEnv) and isinstance(envs, VectorEnv)
    assert envs.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    single = SingleRodEnv()
    assert envs.single_observation_space == single.observation_space
    assert envs.single_action_space == single.action_space
    assert envs.observation_space.shape == (3, *single.observation_space.shape)
    obs, infos = envs.reset(seed=0)
    assert obs.shape == (3, 14) and obs.dtype == np.float32
    obs, rewards, terminated, truncated, infos = envs.step(envs.action_space.sample())
    assert rewards.dtype == np.float64 and rewards.shape == (3,)
    assert terminated.dtype == np.bool_ and truncated.dtype == np.bool_
    assert infos["position_m"].shape == (3,) and infos["_position_m"].all()
    assert infos["safety_events"]["relief"].dtype == np.bool_
    assert envs.observation_space.contains(obs)
    envs.close()
    envs.close()


def test_make_vec_passes_options_and_same_step_mode():
    envs = gymnasium.make_vec(
        valveless.ENV_ID,
        num_envs=2,
        vectorization_mode="vector_entry_point",
        valve_actions=True,
        autoreset_mode=AutoresetMode.SAME_STEP,
    )
    assert envs.single_action_space.shape == (3,)
    assert envs.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP


@pytest.mark.parametrize("valve_actions", [False, True])
def test_next_step_vector_equals_single_envs_env_by_env(valve_actions):
    n, steps, seed = 3, 130, 100
    scenario = short_scenario(1.0)  # 50 periods: several episode ends per environment
    envs = SingleRodVectorEnv(n, scenario=scenario, valve_actions=valve_actions)
    singles = [SingleRodEnv(scenario=scenario, valve_actions=valve_actions) for _ in range(n)]
    a = 3 if valve_actions else 1
    obs, infos = envs.reset(seed=seed)
    single_resets = [env.reset(seed=seed + i) for i, env in enumerate(singles)]
    for i, (o, info) in enumerate(single_resets):
        np.testing.assert_array_equal(obs[i], o)
        for key, value in flat(info).items():
            assert flat(infos)[key][i] == value, key
    pending = [False] * n
    ends = 0
    for step in range(steps):
        actions = actions_for(step, n, a)
        obs, rewards, terminated, truncated, infos = envs.step(actions)
        vinfo = flat(infos)
        for i, env in enumerate(singles):
            if pending[i]:  # next-step autoreset: the single env is reset by hand
                o, info = env.reset()
                r, te, tr = 0.0, False, False
                pending[i] = False
            else:
                o, r, te, tr, info = env.step(actions[i])
                pending[i] = te or tr
                ends += te or tr
            np.testing.assert_array_equal(obs[i], o, err_msg=f"env {i} step {step}")
            assert (rewards[i], terminated[i], truncated[i]) == (r, te, tr), f"env {i} step {step}"
            for key, value in flat(info).items():
                assert vinfo[key][i] == value, f"{key} env {i} step {step}"
    assert ends >= n, "the run crossed episode ends"


def test_same_step_vector_equals_single_envs_and_reports_final_obs():
    n, steps, seed = 2, 120, 7
    scenario = short_scenario(1.0)
    envs = SingleRodVectorEnv(n, scenario=scenario, autoreset_mode="same_step")
    singles = [SingleRodEnv(scenario=scenario) for _ in range(n)]
    envs.reset(seed=seed)
    for i, env in enumerate(singles):
        env.reset(seed=seed + i)
    ends = 0
    for step in range(steps):
        actions = actions_for(step, n)
        obs, rewards, terminated, truncated, infos = envs.step(actions)
        for i, env in enumerate(singles):
            o, r, te, tr, _ = env.step(actions[i])
            assert (rewards[i], terminated[i], truncated[i]) == (r, te, tr)
            if te or tr:
                ends += 1
                assert infos["_final_obs"][i]
                np.testing.assert_array_equal(infos["final_obs"][i], o)
                o, _ = env.reset()
            else:
                assert "final_obs" not in infos or not infos["_final_obs"][i]
            np.testing.assert_array_equal(obs[i], o, err_msg=f"env {i} step {step}")
    assert ends >= n


def test_results_are_identical_on_one_and_two_threads():
    n = 2 * PARALLEL_MIN_BATCH
    runs = []
    for threads in (1, 2):
        envs = SingleRodVectorEnv(n, scenario=short_scenario(1.0), num_threads=threads)
        assert envs.num_threads == threads
        obs, _ = envs.reset(seed=5)
        rows = [obs]
        for step in range(120):
            o, r, te, tr, info = envs.step(actions_for(step, n))
            rows += [o, r, te, tr, info["pressure_a_pa"], info["energy"]["pump_delivered_j"]]
        runs.append(rows)
    for x, y in zip(*runs, strict=True):
        np.testing.assert_array_equal(x, y)


def test_seeds_are_per_environment_like_gymnasium():
    envs = SingleRodVectorEnv(4)
    by_int, _ = envs.reset(seed=10)
    by_list, _ = envs.reset(seed=[10, 11, 12, 13])
    np.testing.assert_array_equal(by_int, by_list)
    shifted, _ = envs.reset(seed=[11, 12, 13, 14])
    np.testing.assert_array_equal(by_int[1:], shifted[:3])
    assert not np.array_equal(by_int[0], by_int[1]), "environments get different seeds"
    other, infos = envs.reset(seed=99)
    assert not np.array_equal(by_int, other)
    # Unseeded resets continue each environment's stream, reproducibly.
    envs.reset(seed=10)
    a = envs.reset()[1]["episode_seed"]
    envs.reset(seed=10)
    b = envs.reset(seed=[None] * 4)[1]["episode_seed"]
    np.testing.assert_array_equal(a, b)


def test_vector_env_pickles_its_arguments():
    envs = SingleRodVectorEnv(2, scenario=short_scenario(), valve_actions=True, num_threads=1)
    copy = pickle.loads(pickle.dumps(envs))
    assert copy.single_action_space.shape == (3,) and copy.num_threads == 1
    np.testing.assert_array_equal(envs.reset(seed=3)[0], copy.reset(seed=3)[0])


def test_include_info_false_returns_empty_infos():
    envs = SingleRodVectorEnv(2, include_info=False)
    assert envs.reset(seed=0)[1] == {}
    assert envs.step(np.zeros((2, 1), np.float32))[4] == {}


# ---------------------------------------------------------------------------- bad input


def test_bad_actions_and_seeds_raise_value_errors_naming_the_input():
    envs = SingleRodVectorEnv(3)
    envs.reset(seed=0)
    with pytest.raises(valveless.InvalidInputError, match=r"actions.*\(3, 2\).*\(3, 1\)"):
        envs.step(np.zeros((3, 2), np.float32))
    with pytest.raises(valveless.InvalidInputError, match=r"actions.*\(3,\)"):
        envs.step(np.zeros(3, np.float32))
    bad = np.zeros((3, 1), np.float32)
    bad[2, 0] = np.nan
    with pytest.raises(valveless.InvalidInputError, match=r"actions.*= 2.*finite"):
        envs.step(bad)
    with pytest.raises(valveless.InvalidInputError, match="seed"):
        envs.reset(seed=[1, 2])
    with pytest.raises(valveless.InvalidInputError, match="seed"):
        envs.reset(seed=[1, None, 3])
    with pytest.raises(ValueError, match="'added_mass_kg'"):
        envs.reset(options={"added_mass_kg": 1.0})


@pytest.mark.parametrize(
    "kwargs, error, match",
    [
        ({"num_envs": 0}, ValueError, "num_envs"),
        ({"num_threads": -1}, ValueError, "num_threads"),
        # Refused before a billion seeds or threads are made.
        ({"num_envs": 10**9}, valveless.InvalidInputError, "num_envs.*≤ 65536"),
        ({"num_threads": 10**6}, valveless.InvalidInputError, "num_threads.*≤ 1024"),
        ({"num_envs": 2.0}, valveless.InvalidInputError, "num_envs"),
        ({"include_info": "no"}, valveless.ConfigError, "include_info"),
        ({"max_episode_steps": "long"}, valveless.InvalidInputError, "max_episode_steps"),
        ({"autoreset_mode": AutoresetMode.DISABLED}, ValueError, "autoreset_mode"),
        ({"preset": "nope"}, valveless.UnknownNameError, "nope"),
        ({"max_episode_steps": 100}, ValueError, "max_episode_steps=100.*2000"),
        ({"scenario": "step", "suite": "nope-v9"}, valveless.ConfigError, "nope-v9"),
        ({"scenario": "nope", "suite": "thesis-v1"}, valveless.UnknownNameError, "no scenario `nope`"),
        ({"render_mode": "rgb_array"}, ValueError, "render"),
    ],
)
def test_bad_vector_arguments_raise_clear_errors(kwargs, error, match):
    with pytest.raises(error, match=match):
        SingleRodVectorEnv(**{"num_envs": 2, **kwargs})


def test_core_vector_buffers_are_checked_and_step_into_writes_in_place():
    v = VecTask(seeds=[1, 2], autoreset="same-step", num_threads=1)
    v.reset([1, 2])
    o = v.observation_size
    obs, fin = np.zeros((2, o), np.float32), np.zeros((2, o), np.float32)
    rew, te, tr = np.zeros(2), np.zeros(2, bool), np.zeros(2, bool)
    actions = np.full((2, 1), 0.3, np.float32)
    v.step_into(actions, obs, rew, te, tr, fin)
    w = VecTask(seeds=[1, 2], autoreset="same-step", num_threads=1)
    w.reset([1, 2])
    expected = w.step(actions)
    np.testing.assert_array_equal(obs, expected[0])
    np.testing.assert_array_equal(rew, expected[1])
    with pytest.raises(valveless.InvalidInputError, match="rewards"):
        v.step_into(actions, obs, np.zeros(3), te, tr, fin)
    with pytest.raises(TypeError):
        v.step_into(actions, obs, rew.astype(np.float32), te, tr, fin)
    with pytest.raises(valveless.InvalidInputError, match="autoreset"):
        VecTask(seeds=[1], autoreset="sometimes")
    with pytest.raises(valveless.InvalidInputError, match="num_envs"):
        VecTask(seeds=[])
    with pytest.raises(valveless.InvalidInputError, match=r"num_envs.*≤ 65536"):
        VecTask(seeds=[0] * (valveless._core.MAX_NUM_ENVS + 1))
    with pytest.raises(valveless.InvalidInputError, match=r"num_threads.*≤ 1024"):
        VecTask(seeds=[0], num_threads=valveless._core.MAX_NUM_THREADS + 1)
    with pytest.raises(valveless.InvalidInputError, match="index"):
        v.final_info(2)
    with pytest.raises(valveless.InvalidInputError, match="index"):
        v.episode(2)


def test_a_batch_whose_episodes_would_not_fit_in_memory_is_refused_before_it_is_built():
    # 1000 episodes of 40 s at 10 kHz: 4e8 reference samples, about 10 GB.
    with pytest.raises(valveless.InvalidInputError, match=r"num_envs.*1000 environments × 400000 periods"):
        SingleRodVectorEnv(1000, control_rate_hz=10_000.0)
    envs = SingleRodVectorEnv(2, control_rate_hz=10_000.0)
    assert envs.max_episode_steps == 400_000
    with pytest.raises(valveless.InvalidInputError, match="index"):
        envs.episode(-1)


def same_info(a, b):
    """Vector infos equal key by key, masks and dtypes included."""
    assert a.keys() == b.keys()
    for key, value in a.items():
        if isinstance(value, dict):
            same_info(value, b[key])
        else:
            assert value.dtype == b[key].dtype, key
            np.testing.assert_array_equal(value, b[key], err_msg=key)


@pytest.mark.parametrize("num_envs, threads", [(2, 1), (2 * PARALLEL_MIN_BATCH, 2)])
def test_step_with_info_equals_step_then_info_and_its_infos_stay_put(num_envs, threads):
    """The infos that ``step_with_info`` makes while the workers step hold the values that
    ``info()`` reads after ``step``, in their own arrays: a later step leaves them as they were."""
    seeds = list(range(num_envs))
    a = VecTask(short_scenario(1.0), seeds=seeds, autoreset="same-step", num_threads=threads)
    b = VecTask(short_scenario(1.0), seeds=seeds, autoreset="same-step", num_threads=threads)
    a.reset(seeds)
    b.reset(seeds)
    kept = []
    ends = 0
    for step in range(120):
        actions = actions_for(step, num_envs)
        masks = step % 3 != 0
        *outputs, infos = a.step_with_info(actions, masks)
        expected = b.step(actions)
        for x, y in zip(outputs, expected, strict=True):
            np.testing.assert_array_equal(x, y)
        same_info(infos, b.info(masks))
        assert ("_position_m" in infos) == masks
        if masks:
            # Every key and step shares one all-true mask: nobody may make it writable.
            with pytest.raises(ValueError, match="WRITEABLE"):
                infos["_position_m"].setflags(write=True)
        ends += int(expected[2].sum() + expected[3].sum())
        kept.append((infos, {k: np.array(v) for k, v in flat(infos).items()}))
    assert ends > 0, "the rollout must cross episode ends"
    for infos, values in kept:
        for key, value in flat(infos).items():
            np.testing.assert_array_equal(value, values[key], err_msg=key)


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs os.fork")
def test_a_batch_built_before_fork_raises_in_the_child_and_a_new_one_steps():
    n = PARALLEL_MIN_BATCH
    parallel = VecTask(seeds=list(range(n)), num_threads=2)
    serial = VecTask(seeds=list(range(n)), num_threads=1)
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:  # child: report and leave without running pytest's teardown
        code = 0
        try:
            serial.step(np.zeros((n, 1), np.float32))  # on the calling thread: fine
            try:
                parallel.step(np.zeros((n, 1), np.float32))
                code = 3
            except RuntimeError as e:
                code = 0 if "fork" in str(e) else 4
            # A batch built in the child steps on threads of its own, as a serial one would.
            if code == 0:
                rows = []
                for threads in (2, 1):
                    fresh = VecTask(seeds=list(range(n)), num_threads=threads)
                    fresh.reset()
                    rows.append([fresh.step(np.full((n, 1), 0.3, np.float32))[0] for _ in range(20)])
                code = 0 if np.array_equal(np.array(rows[0]), np.array(rows[1])) else 6
        except BaseException:
            code = 5
        os.write(write, bytes([code]))
        os._exit(0)
    os.close(write)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        done, _ = os.waitpid(pid, os.WNOHANG)
        if done:
            break
        time.sleep(0.05)
    else:
        os.kill(pid, 9)
        os.waitpid(pid, 0)
        pytest.fail("the forked child hung")
    assert os.read(read, 1) == b"\x00"
    os.close(read)
    # The parent's batch still steps on its threads.
    parallel.step(np.zeros((n, 1), np.float32))


def test_same_step_reports_the_ended_episodes_final_info():
    envs = gymnasium.make_vec(
        "valveless/SingleRod-v0",
        num_envs=2,
        vectorization_mode="vector_entry_point",
        autoreset_mode=gymnasium.vector.AutoresetMode.SAME_STEP,
    )
    envs.reset(seed=3)
    for _ in range(500):
        _, _, terminated, truncated, infos = envs.step(np.ones((2, 1), dtype=np.float32))
        if terminated[0]:
            assert infos["_final_info"][0] and not infos["_final_info"][1]
            final = infos["final_info"][0]
            assert any(final["safety_events"].values()) and final["position_m"] > 0.45
            break
    else:
        raise AssertionError("full extension never ended the episode")
    envs.close()
