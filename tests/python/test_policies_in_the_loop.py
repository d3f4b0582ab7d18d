"""Policies trained in the loop they are deployed in: the `vl` valve loop inside the training
batch, and residual policies on a classical base, with the delay-augmented observation (the last
commands sent, the measured motion). Short smoke runs: train a few hundred steps, export, load in
Rust (golden vectors), and check that the benchmark, the Python controller and the training
environment agree."""

import json
import shutil
from pathlib import Path

import gymnasium
import numpy as np
import pytest

import valveless
from valveless import _core, controllers, policy, train

ROOT = Path(__file__).resolve().parents[2]


def smoke_config(tmp_path, name, algo):
    """A committed in-the-loop config cut down to a smoke run."""
    shutil.copy(ROOT / "policies/configs/training-wide.toml", tmp_path / "training-wide.toml")
    text = (ROOT / f"policies/configs/{name}.toml").read_text()
    text = text.replace('seeds = "9001..9008"', 'seeds = "9001"')
    short = {"every_steps": "400", "learning_starts": "100", "n_steps": "32", "batch_size": "64",
             "num_envs": "4", "buffer_size": "5000"}
    lines = [f"{line.split('=')[0].strip()} = {short[line.split('=')[0].strip()]}"
             if line.split("=")[0].strip() in short else line for line in text.splitlines()]
    path = tmp_path / f"{name}.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("name,algo,base", [("ppo-vl", "ppo", "vl"), ("residual-ppo", "ppo", "hybrid+vl")])
def test_a_policy_trained_in_the_loop_runs_with_its_base_everywhere(tmp_path, name, algo, base):
    config = smoke_config(tmp_path, name, algo)
    out = tmp_path / "policy"
    assert train.main(["--algo", algo, "--config", str(config), "--timesteps", "400", "--seed", "0",
                       "--out", str(out), "--no-progress"]) == 0
    manifest = policy.read_manifest(out)
    assert manifest["base"] == base
    layout = manifest["observation"]["layout"]
    assert (layout["command_history"], layout["position_history"], layout["base_command"]) == (10, 4, True)
    assert manifest["observation"]["fields"][-1] == "base_pump_command"

    # The benchmark runs the policy with its base; from Python the controller gives bitwise the
    # benchmark's commands on the same episode.
    spec = f"policy:{out}"
    bench = _core.bench_run("step", spec, 1, suite="thesis-v1")
    assert bench["result"]["controller"] == spec
    env = gymnasium.make("valveless/SingleRod-v0", scenario="step", suite="thesis-v1",
                         terminate_on_safety_event=False)
    c = controllers.make(spec, env)
    obs, _ = env.reset(seed=1)
    c.reset()
    commands = []
    for _ in range(len(bench["trace"]["pump_current_ma"])):
        command = c.act(obs)
        commands.append((command.pump_current_ma, command.valve_a, command.valve_b))
        obs, *_ = env.step(command)
    trace = bench["trace"]
    assert commands == list(zip(trace["pump_current_ma"], trace["valve_a"], trace["valve_b"]))
    if base == "hybrid+vl":
        # Its correction is bounded: the first period, before the runs part ways, is within the
        # limit of the base's own command.
        alone = _core.bench_run("step", "hybrid+vl", 1, suite="thesis-v1")["trace"]
        limit = manifest["action"]["correction_limit_ma"]
        assert abs(trace["pump_current_ma"][0] - alone["pump_current_ma"][0]) <= limit

    # Composing the base's parts again is refused: the policy runs them already.
    with pytest.raises(ValueError, match="runs `vl` already"):
        _core.bench_run("step", f"{spec}+vl", 1, suite="thesis-v1")


def test_the_training_env_runs_the_base_and_observes_its_command_and_history():
    kwargs = dict(scenario="step", suite="thesis-v1", terminate_on_safety_event=False,
                  command_history=3, position_history=2)
    residual = gymnasium.make("valveless/SingleRod-v0", base="hybrid+vl", pump_action="correction",
                              correction_limit_ma=250.0, **kwargs)
    names = residual.unwrapped.observation_names
    assert names[-6:] == ["sent_pump_command_1", "sent_pump_command_2", "sent_pump_command_3",
                          "position_change_1", "position_change_2", "base_pump_command"]
    obs, _ = residual.reset(seed=1)
    alone = _core.bench_run("step", "hybrid+vl", 1, suite="thesis-v1")["trace"]["pump_current_ma"]
    i_max = 1800.0
    # With a zero correction the residual env is hybrid+vl itself, and the observation reads
    # its command before the agent acts and the command sent after.
    for k in range(50):
        assert obs[-1] == np.float32(alone[k] / i_max)
        # The base's own command asks for no correction.
        assert residual.unwrapped.action_of(valveless.Command(alone[k])) == np.zeros(1, np.float32)
        obs, *_ = residual.step(np.zeros(1, np.float32))
        assert obs[names.index("sent_pump_command_1")] == np.float32(max(-1.0, min(1.0, alone[k] / i_max)))
    with pytest.raises(valveless.ConfigError, match="correction.*base"):
        gymnasium.make("valveless/SingleRod-v0", pump_action="correction")
    with pytest.raises(valveless.ConfigError, match="base.*pid"):
        gymnasium.make("valveless/SingleRod-v0", base="pid")
    with pytest.raises(valveless.ConfigError, match="command_history"):
        gymnasium.make("valveless/SingleRod-v0", command_history=_core.MAX_HISTORY + 1)


ONE_SCENARIO_SUITE = """\
schema = "valveless.suite/1"
name = "one"
version = "1.0.0"
description = "One built-in scenario"

[[scenarios]]
name = "step"
scenario = "step-143kg"
"""


def test_the_leaderboard_names_a_residual_policys_base(tmp_path):
    config = smoke_config(tmp_path, "residual-ppo", "ppo")
    out = tmp_path / "residual"
    assert train.main(["--algo", "ppo", "--config", str(config), "--timesteps", "200", "--seed", "0",
                       "--out", str(out), "--no-progress"]) == 0
    suite = tmp_path / "one.toml"
    suite.write_text(ONE_SCENARIO_SUITE)
    results = _core.bench_suite(str(suite), [f"policy:{out}", "hybrid+vl"], [1])
    board = _core.leaderboard_markdown(results)
    assert f"`policy:{out}` (on `hybrid+vl`)" in board
    assert "| `hybrid+vl` |" in board, "a classical controller keeps its plain name"
