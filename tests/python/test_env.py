"""The single environment ``valveless/SingleRod-v0``: gymnasium's checker, determinism, types,
layout against the docs, pickling, bad input and rendering."""

from __future__ import annotations

import json
import math
import pickle
import re
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import valveless
from valveless import SingleRodEnv
from valveless._core import Task

from conftest import short_scenario


def rollout(env, seed, steps, actions=None, reset_on_end=True):
    """Observations, rewards, flags and infos of `steps` steps after `reset(seed=seed)`."""
    rng = np.random.default_rng(1234)
    obs, info = env.reset(seed=seed)
    out = [(obs, None, None, None, info)]
    for k in range(steps):
        a = actions[k] if actions is not None else rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
        obs, r, te, tr, info = env.step(a)
        out.append((obs, r, te, tr, info))
        if (te or tr) and reset_on_end:
            obs, info = env.reset()
            out.append((obs, None, None, None, info))
    return out


def assert_same(a, b):
    assert len(a) == len(b)
    for k, (x, y) in enumerate(zip(a, b, strict=True)):
        np.testing.assert_array_equal(x[0], y[0], err_msg=f"observation {k}")
        assert x[1:4] == y[1:4], f"reward/flags {k}"
        assert x[4] == y[4], f"info {k}"


# ---------------------------------------------------------------------------- gymnasium API


@pytest.mark.parametrize(
    "kwargs",
    [{}, {"valve_actions": True}, {"pump_action": "displacement", "preview_steps": 0}],
)
def test_check_env_passes_on_the_unwrapped_env_without_any_warning(kwargs):
    env = gymnasium.make(valveless.ENV_ID, **kwargs)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    assert [str(w.message) for w in caught] == []


def test_check_env_passes_through_make_with_the_passive_checker_on():
    env = gymnasium.make(valveless.ENV_ID, render_mode="rgb_array")
    assert any(isinstance(e, gymnasium.wrappers.PassiveEnvChecker) for e in _wrappers(env))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    # The only remark: check_env prefers the unwrapped env (it is checked above).
    assert all("different from the unwrapped" in str(w.message) for w in caught), [
        str(w.message) for w in caught
    ]


def _wrappers(env):
    while isinstance(env, gymnasium.Wrapper):
        yield env
        env = env.env


def test_registration_names_both_entry_points_and_leaves_the_episode_length_to_the_scenario():
    spec = gymnasium.spec(valveless.ENV_ID)
    assert spec.entry_point == "valveless.envs:SingleRodEnv"
    assert spec.vector_entry_point == "valveless.vector:SingleRodVectorEnv"
    assert spec.max_episode_steps is None
    env = gymnasium.make(
        valveless.ENV_ID, scenario="two-sine-143kg", suite="thesis-v1", terminate_on_safety_event=False
    )
    env.reset(seed=0)
    steps, truncated = 0, False
    while not truncated:
        *_, terminated, truncated, _ = env.step(np.zeros(1, np.float32))
        assert not terminated
        steps += 1
    assert steps == env.unwrapped.max_episode_steps == 3000, "the suite's 60 s at 50 Hz"


def test_step_returns_python_types_and_float32_observations():
    env = gymnasium.make(valveless.ENV_ID)
    obs, info = env.reset(seed=3)
    assert obs.dtype == np.float32 and obs.shape == env.observation_space.shape
    obs, reward, terminated, truncated, info = env.step(np.array([0.2], np.float32))
    assert obs.dtype == np.float32
    assert type(reward) is float and type(terminated) is bool and type(truncated) is bool
    assert type(info["position_m"]) is float and type(info["safety_events"]["relief"]) is bool
    assert env.action_space == gymnasium.spaces.Box(-1, 1, (1,), np.float32)


def test_reward_is_minus_the_sum_of_its_reported_terms():
    env = SingleRodEnv()
    env.reset(seed=5)
    for _ in range(20):
        _, reward, _, _, info = env.step(np.array([0.4], np.float32))
        assert math.isclose(reward, -sum(info["reward_terms"].values()), rel_tol=1e-12, abs_tol=1e-15)


def test_info_reports_true_state_energy_and_safety_events():
    env = SingleRodEnv()
    env.reset(seed=7)
    info = {}
    terminated = False
    for _ in range(env.max_episode_steps):
        _, _, terminated, _, info = env.step(np.array([1.0], np.float32))
        if terminated:
            break
    assert terminated, "full pump current drives the rod into the end stop or the relief valve"
    assert any(info["safety_events"].values())
    assert info["reward_terms"]["safety"] > 0
    assert info["energy"]["pump_delivered_j"] > 0
    assert 0 <= info["position_m"] <= env.episode["params"]["cylinder"]["stroke_m"] + 0.01
    with pytest.raises(valveless.ResetNeeded, match="reset"):
        env.step(np.array([0.0], np.float32))


def test_episode_exposes_the_drawn_parameters_and_seed():
    env = SingleRodEnv()
    _, info = env.reset(seed=11)
    episode = env.episode
    assert episode["seed"] == info["episode_seed"]
    mass = episode["params"]["load"]
    assert 15.0 <= mass["platform_mass_kg"] + mass["added_mass_kg"] <= 157.8
    assert episode["nominal"]["cylinder"]["stroke_m"] == pytest.approx(0.508)


# ---------------------------------------------------------------------------- determinism


def test_same_seed_gives_an_identical_run_and_another_seed_differs():
    a = rollout(SingleRodEnv(scenario=short_scenario()), seed=42, steps=120)
    b = rollout(SingleRodEnv(scenario=short_scenario()), seed=42, steps=120)
    c = rollout(SingleRodEnv(scenario=short_scenario()), seed=43, steps=120)
    assert_same(a, b)
    assert not np.array_equal(a[0][0], c[0][0]) or a[5][1] != c[5][1]


def test_unseeded_reset_continues_the_seeded_stream_reproducibly():
    env = SingleRodEnv()
    env.reset(seed=9)
    first = [env.reset()[0] for _ in range(3)]
    env.reset(seed=9)
    again = [env.reset()[0] for _ in range(3)]
    for x, y in zip(first, again, strict=True):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(first[0], first[1])


def test_unseeded_environments_are_random():
    a, b = SingleRodEnv(), SingleRodEnv()
    assert a.reset()[1]["episode_seed"] != b.reset()[1]["episode_seed"]


# ---------------------------------------------------------------------------- layout and docs


def _doc_table(section):
    doc = SingleRodEnv.__doc__
    body = doc.split(f"## {section}")[1].split("## ")[0]
    rows = [line.strip() for line in body.splitlines() if line.strip().startswith("|")]
    return [[c.strip() for c in row.strip("|").split("|")] for row in rows[2:]]


def _doc_layout(preview_steps, valve_actions, command_history=0, position_history=0, base=False):
    names, units, scales, bounds = [], [], [], []
    counts = {"reference_preview_{k}": preview_steps, "sent_pump_command_{k}": command_history,
              "position_change_{k}": position_history}
    for _, name, unit, _, offset, scale, limits in _doc_table("Observation Space"):
        if ("valve" in name and not valve_actions) or (name == "base_pump_command" and not base):
            continue
        offset, scale = float(offset), float(scale)
        low, high = ((float(x) - offset) / scale for x in limits.strip("[]").replace("−", "-").split(","))
        expanded = [name.format(k=k) for k in range(1, counts[name] + 1)] if "{k}" in name else [name]
        names += expanded
        units += [unit] * len(expanded)
        scales += [(offset, scale)] * len(expanded)
        bounds += [(low, high)] * len(expanded)
    return names, units, scales, bounds


@pytest.mark.parametrize("preview_steps, valve_actions, history, base",
                         [(5, False, 0, None), (2, True, 0, None), (0, False, 0, None), (5, False, 3, "vl")])
def test_observation_layout_matches_the_rust_layout_and_the_docstring(preview_steps, valve_actions, history, base):
    env = SingleRodEnv(preview_steps=preview_steps, valve_actions=valve_actions, command_history=history,
                       position_history=history, base=base)
    config = {"preview_steps": preview_steps, "valve_actions": valve_actions, "command_history": history,
              "position_history": history, "base": base}
    core = Task(config=json.dumps(config))
    assert env.observation_names == core.observation_names
    assert env.observation_units == core.observation_units
    names, units, scales, bounds = _doc_layout(preview_steps, valve_actions, history, history, base is not None)
    assert env.observation_names == names
    assert env.observation_units == units
    assert list(zip(env.observation_offsets, env.observation_scales)) == scales
    low, high = np.array(bounds, np.float32).T
    np.testing.assert_allclose(env.observation_space.low, low, rtol=1e-6)
    np.testing.assert_allclose(env.observation_space.high, high, rtol=1e-6)
    assert env.observation_space.shape == (8 + preview_steps + env.action_space.shape[0] + 2 * history + (base is not None),)


def test_the_observation_scales_are_fixed_not_the_scenarios_nominal_values():
    # 1200 rpm reads 1.2 whatever the scenario's nominal speed or preset.
    for scenario in ("randomized", "ch3-step"):  # the testbed and the Ch. 3 cylinder
        env = SingleRodEnv(scenario=scenario)
        i = env.observation_names.index("shaft_speed")
        assert env.observation_scales[i] == 1000.0 and env.observation_offsets[i] == 0.0


def test_a_seed_gives_the_benchmarks_episode():
    env = SingleRodEnv(scenario="randomized")
    env.reset(seed=4)
    assert env.episode["seed"] == 4
    env.reset()
    assert env.episode["seed"] != 4, "an unseeded reset draws the next episode of the stream"


def test_reward_weight_table_lists_the_rust_defaults():
    documented = {row[0]: float(row[1]) for row in _doc_table("Rewards")}
    assert documented == Task().config["reward"]


def test_observations_stay_inside_the_space_even_through_safety_events():
    env = SingleRodEnv(scenario=short_scenario(3.0))
    rng = np.random.default_rng(0)
    for seed in range(6):
        obs, _ = env.reset(seed=seed)
        assert env.observation_space.contains(obs)
        done = False
        while not done:
            a = np.array([rng.choice([-1.0, 1.0, rng.uniform(-1, 1)])], np.float32)
            obs, _, te, tr, _ = env.step(a)
            assert env.observation_space.contains(obs), dict(zip(env.observation_names, obs))
            done = te or tr


def test_layout_denormalizes_to_the_measurement():
    env = SingleRodEnv()
    obs, info = env.reset(seed=2)
    value = dict(
        zip(
            env.observation_names,
            np.asarray(obs, float) * env.observation_scales + np.asarray(env.observation_offsets),
            strict=True,
        )
    )
    assert value["reference"] == pytest.approx(info["reference_position_m"], abs=1e-6)
    assert value["position"] == pytest.approx(info["position_m"], abs=1e-4)  # noise, µm steps


# ---------------------------------------------------------------------------- options


def test_env_config_constructor_takes_the_same_keywords():
    env = SingleRodEnv({"valve_actions": True, "preview_steps": 1})
    assert env.action_space.shape == (3,)
    assert env.observation_names[-3:] == ["previous_pump_action", "previous_valve_a_action", "previous_valve_b_action"]
    assert SingleRodEnv.from_config(env.options).observation_names == env.observation_names
    with pytest.raises(ValueError, match="'bogus'"):
        SingleRodEnv({"bogus": 1})
    with pytest.raises(ValueError, match="'valve_actions' given both"):
        SingleRodEnv({"valve_actions": False}, valve_actions=True)


def test_preset_and_control_rate_replace_the_scenarios():
    env = SingleRodEnv(control_rate_hz=100.0)
    assert env.max_episode_steps == 4000 and env.control_period_s == pytest.approx(0.01)
    env = SingleRodEnv(scenario="extend-retract", preset="backhoe")
    assert env.episode["nominal"]["cylinder"]["stroke_m"] == pytest.approx(34 * 0.0254)
    env.reset(seed=0)
    env.step(np.zeros(1, np.float32))


def test_displacement_pump_action_and_valve_actions_step():
    env = SingleRodEnv(pump_action="displacement", valve_actions=True)
    env.reset(seed=1)
    _, _, _, _, info = env.step(np.array([0.5, 1.0, -1.0], np.float32))
    env.step(np.array([0.5, 1.0, -1.0], np.float32))
    assert info["valve_opening_a"] > 0 and info["valve_opening_b"] == 0


# ---------------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    "action, match",
    [
        (np.zeros(2, np.float32), r"action.*\(2,\).*\(1,\)"),
        (np.zeros((1, 1), np.float32), r"action.*\(1, 1\)"),
        (np.array([np.nan], np.float32), r"action.*NaN.*finite"),
        (np.array([np.inf]), r"action.*inf.*finite"),
    ],
)
def test_bad_actions_raise_a_value_error_naming_the_action(action, match):
    env = gymnasium.make(valveless.ENV_ID, disable_env_checker=True)
    env.reset(seed=0)
    with pytest.raises(valveless.InvalidInputError, match=match) as e:
        env.step(action)
    assert isinstance(e.value, ValueError)


@pytest.mark.parametrize(
    "kwargs, error, match",
    [
        ({"preset": "testbd"}, valveless.UnknownNameError, "unknown preset `testbd`.*testbed"),
        ({"scenario": "randomised"}, valveless.UnknownNameError, "unknown scenario `randomised`"),
        ({"scenario": "no/such/file.toml"}, FileNotFoundError, "no/such/file.toml"),
        ({"scenario": {"name": "x"}}, valveless.ConfigError, "missing field `description`"),
        ({"scenario": "randomized", "preset": "ch3"}, valveless.ConfigError, "randomize.moving_mass_kg"),
        ({"reward_weights": {"trackin": 1.0}}, valveless.ConfigError, "reward_weights.*'trackin'.*tracking"),
        ({"reward_weights": {"tracking": -1.0}}, valveless.ConfigError, "reward.tracking"),
        ({"reward_weights": {"tracking": float("nan")}}, ValueError, "reward_weights\\['tracking'\\]"),
        ({"pump_action": "voltage"}, ValueError, "pump_action"),
        ({"preview_steps": -1}, ValueError, "preview_steps"),
        ({"preview_steps": 2, "preview_stride": 0}, ValueError, "preview_stride"),
        ({"control_rate_hz": 0.0}, ValueError, "control_rate_hz"),
        ({"control_rate_hz": 1e9}, ValueError, "control_rate_hz.*≤ 10000 Hz"),
        # A vanishing rate would integrate one step for as long as its period (1e300 s).
        ({"control_rate_hz": 1e-300}, valveless.ConfigError, "control_rate_hz.*≥ 1 Hz"),
        ({"control_rate_hz": 10**400}, valveless.ConfigError, "control_rate_hz.*inf"),
        ({"preview_steps": 2.5}, valveless.ConfigError, "preview_steps"),
        ({"valve_actions": "yes"}, valveless.ConfigError, "valve_actions.*'yes'"),
        ({"preview_steps": 10**9}, ValueError, "preview_steps.*≤ 1000"),
        ({"preview_stride": 10**12}, ValueError, "preview_stride"),
        ({"render_mode": "human"}, ValueError, "render_mode"),
        ({"scenario": 3}, TypeError, "scenario"),
    ],
)
def test_bad_arguments_raise_the_documented_exception_naming_the_problem(kwargs, error, match):
    with pytest.raises(error, match=match):
        SingleRodEnv(**kwargs)


def test_config_errors_are_value_errors_and_unknown_names_are_config_errors():
    # Each class derives from the built-in class the same error raised before it had its own.
    assert issubclass(valveless.ConfigError, ValueError)
    assert issubclass(valveless.UnknownNameError, valveless.ConfigError)
    assert issubclass(valveless.InvalidInputError, ValueError)
    assert issubclass(valveless.ResetNeeded, RuntimeError)
    assert issubclass(valveless.ControllerError, ValueError)
    assert issubclass(valveless.ControllerFailure, RuntimeError)
    assert not issubclass(valveless.ControllerError, valveless.ConfigError)


@pytest.mark.parametrize(
    "action, match",
    [
        ("abc", r"action.*'abc'.*not an array of real numbers"),
        ([None], r"action.*not an array of real numbers"),
        ([[0.1], [0.2, 0.3]], r"action.*not an array of real numbers"),
        (np.array([1 + 2j]), r"action.*complex"),
        ({"pump": 0.1}, r"action.*not an array of real numbers"),
    ],
)
def test_actions_that_are_not_numbers_are_invalid_input_naming_the_action(action, match):
    env = SingleRodEnv()
    env.reset(seed=0)
    with pytest.raises(valveless.InvalidInputError, match=match):
        env.step(action)
    env.step(np.zeros(1, np.float32))


def test_a_large_finite_float64_action_clips_like_its_float32_neighbour():
    # 1e300 would overflow to inf in float32; the documented clipping applies first.
    runs = []
    for a in (np.array([1e300]), np.array([1.0], np.float32)):
        env = SingleRodEnv()
        env.reset(seed=3)
        runs.append(env.step(a)[:4])
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    assert runs[0][1:] == runs[1][1:]


def test_a_bad_reset_seed_is_an_invalid_input_before_gymnasium_sees_it():
    env = SingleRodEnv()
    for seed in ("1", 1.5, -1):
        with pytest.raises(valveless.InvalidInputError, match=r"seed.*non-negative integer"):
            env.reset(seed=seed)
    env.reset(seed=np.int64(4))
    assert env.unwrapped.episode["seed"] == 4


def test_an_episode_without_a_control_period_is_refused_naming_the_duration():
    import tomllib

    scenario = tomllib.loads(valveless.scenario_text("randomized"))
    scenario["duration_s"] = 0.001  # 0.05 periods at 50 Hz
    with pytest.raises(valveless.ConfigError, match=r"duration_s.*no control period"):
        SingleRodEnv(scenario=scenario)


def test_a_bad_field_in_a_scenario_file_is_named_with_the_file(tmp_path):
    text = valveless.scenario_text("randomized").replace("duration_s = 40.0", "duration_s = -1.0")
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(valveless.ConfigError, match=r"bad\.toml.*duration_s.*-1"):
        SingleRodEnv(scenario=path)
    path.write_text("name = [")
    with pytest.raises(valveless.ConfigError, match=r"bad\.toml.*not valid TOML.*line 1"):
        SingleRodEnv(scenario=str(path))
    # An episode too long to hold its reference is refused before anything is allocated.
    path.write_text(valveless.scenario_text("randomized").replace("duration_s = 40.0", "duration_s = 1e6"))
    with pytest.raises(valveless.ConfigError, match=r"bad\.toml.*duration_s.*periods"):
        SingleRodEnv(scenario=path)


def test_a_scenario_file_and_its_dict_give_the_same_episodes(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text(valveless.scenario_text("motor-speed-step"))
    import tomllib

    from_file = rollout(SingleRodEnv(scenario=path), seed=4, steps=30)
    from_dict = rollout(SingleRodEnv(scenario=tomllib.loads(path.read_text())), seed=4, steps=30)
    from_name = rollout(SingleRodEnv(scenario="motor-speed-step"), seed=4, steps=30)
    assert_same(from_file, from_dict)
    assert_same(from_file, from_name)


def test_unknown_reset_options_are_rejected_by_name():
    env = SingleRodEnv()
    env.reset(options={})
    with pytest.raises(ValueError, match="'added_mass_kg'"):
        env.reset(options={"added_mass_kg": 20.0})


def test_extreme_but_valid_inputs_are_accepted_and_bad_seeds_are_clear_errors():
    env = SingleRodEnv()
    env.reset(seed=2**100)  # gymnasium seeds may be any non-negative int (taken modulo 2**64)
    assert env.unwrapped.episode["seed"] == 2**100 % 2**64
    for a in (1e-45, -1e30, 1e30):  # clipped to [-1, 1]
        env.step(np.array([a], np.float32))
    assert env.step(np.array([1.0], np.float32))[4]["reward_terms"]["rate"] == 0.0
    with pytest.raises(OverflowError):
        Task(seed=-1)


# ---------------------------------------------------------------------------- pickling


@pytest.mark.parametrize("through_make", [False, True])
def test_pickled_env_continues_identically(through_make):
    env = gymnasium.make(valveless.ENV_ID) if through_make else SingleRodEnv()
    env.reset(seed=21)
    rng = np.random.default_rng(5)
    for _ in range(37):
        env.step(rng.uniform(-0.5, 0.5, (1,)).astype(np.float32))
    copy = pickle.loads(pickle.dumps(env))
    assert copy.unwrapped.spec == env.unwrapped.spec
    actions = rng.uniform(-0.5, 0.5, (50, 1)).astype(np.float32)
    for a in actions:
        x, y = env.step(a), copy.step(a)
        np.testing.assert_array_equal(x[0], y[0])
        assert x[1:] == y[1:]
    # Same np_random, same episode stream: the next seeded and unseeded resets agree too.
    assert env.unwrapped.np_random.bit_generator.state == copy.unwrapped.np_random.bit_generator.state
    np.testing.assert_array_equal(env.reset()[0], copy.reset()[0])
    assert_same(rollout(env, 8, 20), rollout(copy, 8, 20))


def test_a_fresh_env_pickles_and_a_dict_scenario_travels_inside():
    env = SingleRodEnv(scenario=short_scenario(), valve_actions=True)
    copy = pickle.loads(pickle.dumps(env))
    assert_same(rollout(env, 3, 60), rollout(copy, 3, 60))


# ---------------------------------------------------------------------------- render and close


def test_render_draws_an_rgb_frame_that_follows_the_state():
    env = gymnasium.make(valveless.ENV_ID, render_mode="rgb_array")
    env.reset(seed=1)
    first = env.render()
    assert first.shape == (400, 720, 3) and first.dtype == np.uint8
    for _ in range(25):
        env.step(np.array([0.6], np.float32))
    later = env.render()
    assert later.shape == first.shape
    changed = np.any(first != later, axis=2)
    assert changed[:, :300].any(), "the cylinder moved"
    assert changed[:, 330:].any(), "the pressure plane trajectory grew"


def test_render_without_a_mode_warns_and_returns_none():
    env = SingleRodEnv()
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert env.render() is None


def test_close_is_idempotent():
    env = gymnasium.make(valveless.ENV_ID, render_mode="rgb_array")
    env.reset(seed=0)
    env.close()
    env.close()


def test_docstring_has_gymnasiums_sections():
    doc = SingleRodEnv.__doc__
    sections = re.findall(r"^\s*## (.+)$", doc, flags=re.M)
    assert sections == [
        "Description",
        "Action Space",
        "Observation Space",
        "Rewards",
        "Starting State",
        "Episode End",
        "Arguments",
        "Version History",
    ]


def test_the_typed_stubs_list_exactly_what_the_extension_module_has():
    import ast
    import pathlib

    from valveless import _core

    stub = ast.parse((pathlib.Path(valveless.__file__).parent / "_core.pyi").read_text())
    public = lambda names: {n for n in names if not n.startswith("_") or n == "__version__"}  # noqa: E731
    top, members = set(), {}
    for node in stub.body:
        if isinstance(node, (ast.ClassDef, ast.FunctionDef)):
            top.add(node.name)
        elif isinstance(node, ast.AnnAssign):
            top.add(node.target.id)
        if isinstance(node, ast.ClassDef):
            members[node.name] = public(
                n.name for n in node.body if isinstance(n, ast.FunctionDef) and n.name != "__init__"
            )
    aliases = {"ScenarioInput", "Info"}
    assert top - aliases == public(n for n in dir(_core) if n not in {"valveless"})
    for cls in ("Task", "VecTask"):
        assert members[cls] == public(dir(getattr(_core, cls))), cls
