"""Controllers from Python: valveless.controllers.make, stepped in a gymnasium loop, give the
benchmark's commands and episodes bitwise."""

import gymnasium
import numpy as np
import pytest

import valveless
from valveless import _core, controllers

#: Every controller the leaderboard ranks, plus the inner loops alone and composed otherwise.
SPECS = [
    "p", "pd", "sp", "adaptive", "hybrid",
    "p+vl", "pd+vl", "sp+vl", "adaptive+vl", "hybrid+vl",
    "vl", "vl-pump", "pd+vl-pump",
]


def python_episode(spec, scenario, seed, suite="thesis-v1"):
    """Runs `spec` on the suite scenario through gymnasium to the end, as the benchmark does
    (a safety event fails a benchmark run but does not stop it); returns commands and true
    states."""
    env = gymnasium.make(
        "valveless/SingleRod-v0", scenario=scenario, suite=suite, terminate_on_safety_event=False
    )
    c = controllers.make(spec, env)
    obs, info = env.reset(seed=seed)
    c.reset()
    commands, positions, references = [], [], []
    while True:
        command = c.act(obs)
        commands.append((command.pump_current_ma, command.valve_a, command.valve_b))
        obs, _, terminated, truncated, info = env.step(command)
        positions.append(info["position_m"])
        references.append(info["reference_position_m"])
        if terminated or truncated:
            break
    return np.array(commands), np.array(positions), np.array(references), info


@pytest.mark.parametrize("spec", SPECS)
def test_python_loop_gives_the_benchmark_commands_and_metrics_bitwise(spec):
    for scenario, seed in [("two-sine-143kg", 3), ("step", 1)]:
        commands, positions, references, info = python_episode(spec, scenario, seed)
        bench = _core.bench_run(scenario, spec, seed, suite="thesis-v1")
        trace = bench["trace"]
        expected = np.stack([trace["pump_current_ma"], trace["valve_a"], trace["valve_b"]], axis=1)
        assert commands.shape == expected.shape, (spec, scenario)
        np.testing.assert_array_equal(commands, expected, err_msg=f"{spec} on {scenario}")
        np.testing.assert_array_equal(positions, trace["position_m"], err_msg=spec)
        metrics = bench["result"]["metrics"]
        assert info["energy"]["pump_delivered_j"] == metrics["pump_energy_j"], spec
        rms = float(np.sqrt(np.mean(np.square(references - positions))))
        assert rms == pytest.approx(metrics["rms_error_m"], rel=1e-12), spec


def test_adaptive_tracks_better_than_p():
    def rms(spec):
        _, positions, references, _ = python_episode(spec, "two-sine-82kg", 2)
        return float(np.sqrt(np.mean(np.square(references - positions))))

    assert rms("adaptive") < 0.6 * rms("p")


def test_valve_commands_reach_the_plant_without_valve_actions():
    env = gymnasium.make("valveless/SingleRod-v0", scenario="critical-mass-68kg", suite="thesis-v1")
    assert env.action_space.shape == (1,)
    c = controllers.make("p+vl", env)
    obs, _ = env.reset(seed=0)
    opened = 0.0
    for _ in range(300):
        command = c.act(obs)
        obs, _, terminated, truncated, info = env.step(command)
        opened = max(opened, info["valve_opening_a"], info["valve_opening_b"])
    assert opened > 0.0, "vl opened a flow-control valve"
    action = env.unwrapped.action_of(valveless.Command(900.0, 0.5, 0.5))
    assert action.shape == (1,) and action[0] == pytest.approx(0.5)


def test_configuration_and_diagnostics():
    env = gymnasium.make("valveless/SingleRod-v0")
    c = controllers.make("adaptive", env, error_pole=0.85)
    assert c.config["error_pole"] == 0.85
    obs, _ = env.reset(seed=0)
    c.act(obs)
    d = c.diagnostics()
    assert {"a1", "a2", "b"} <= set(d)
    default = controllers.make("p")  # a default env when none is given
    assert default.name == "p"


def test_bad_input_names_the_problem():
    env = gymnasium.make("valveless/SingleRod-v0")
    with pytest.raises(ValueError, match="unknown controller `pid`"):
        controllers.make("pid", env)
    with pytest.raises(ValueError, match="gain"):
        controllers.make("p", env, gain=1.0)
    with pytest.raises(TypeError):
        controllers.make("p", gymnasium.make("CartPole-v1"))
    with pytest.raises(valveless.InvalidInputError, match="finite"):
        env.reset(seed=0)
        env.step(valveless.Command(float("nan")))


@pytest.mark.parametrize(
    "spec, config, match",
    [
        ("pid", {}, r"unknown controller `pid`"),
        ("adaptive+vl+vl", {}, r"adaptive\+vl\+vl.*`vl` appears twice"),
        ("p", {"gain": 1.0}, r"controller `p`.*unknown field `gain`"),
        ("p", {"gain_per_m": -3.0}, r"controller `p`.*gain_per_m = -3: must be finite and > 0"),
        ("pd", {"derivative_time_constant_s": -0.04}, r"controller `pd`.*derivative_time_constant_s = -0.04"),
        ("vl", {"oscillation_gain": 2.0}, r"controller `vl`.*oscillation_gain = 2: must be in \[0, 1\]"),
        # NaN cannot travel through JSON: the Python side names it.
        ("p", {"gain_per_m": float("nan")}, r"controller `p`.*gain_per_m = nan: must be finite"),
        ("adaptive+vl", {"vl": {"mean_time_constant_s": float("inf")}}, r"vl\.mean_time_constant_s = inf"),
        ("policy:/no/such/export", {}, r"policy export `/no/such/export/manifest.json`: cannot read"),
    ],
)
def test_a_controller_that_cannot_be_built_is_a_controller_error_naming_it(spec, config, match):
    env = gymnasium.make("valveless/SingleRod-v0")
    with pytest.raises(valveless.ControllerError, match=match) as e:
        controllers.make(spec, env, **config)
    assert isinstance(e.value, ValueError), "caught by `except ValueError` as before"
    # The environment is untouched and a valid controller still drives it.
    c = controllers.make("p", env)
    env.reset(seed=0)
    env.step(c.act())


def test_the_core_refuses_a_controller_config_that_is_not_a_json_object():
    task = _core.Task()
    with pytest.raises(valveless.ControllerError, match=r"controller `p`.*JSON object"):
        _core.Controller("p", task, "[1]")
    with pytest.raises(valveless.ControllerError, match=r"controller `p`.*not JSON"):
        _core.Controller("p", task, "{gain")
