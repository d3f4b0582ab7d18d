"""A short training run end to end: python -m valveless.train → export → the Rust policy
controller loads it (golden vectors) → it runs in the benchmark and from Python, agreeing with
stable-baselines3's own actions."""

import json
import shutil
from pathlib import Path

import gymnasium
import numpy as np
import pytest

import valveless
from valveless import _core, controllers, policy, train

ROOT = Path(__file__).resolve().parents[2]


def short_config(tmp_path, algo):
    """The committed config of `algo`, cut down to a smoke run."""
    shutil.copy(ROOT / "policies/configs/training.toml", tmp_path / "training.toml")
    text = (ROOT / f"policies/configs/{algo}.toml").read_text()
    text = text.replace('seeds = "9001..9008"', 'seeds = "9001..9002"')
    for key in ("every_steps", "learning_starts", "n_steps", "batch_size", "num_envs", "buffer_size"):
        lines = []
        for line in text.splitlines():
            if line.startswith(f"{key} ="):
                line = f"{key} = " + {"every_steps": "600", "learning_starts": "100", "n_steps": "64",
                                        "batch_size": "64", "num_envs": "4", "buffer_size": "5000"}[key]
            lines.append(line)
        text = "\n".join(lines) + "\n"
    path = tmp_path / f"{algo}.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("algo", ["sac", "ppo", "td3"])
def test_a_short_training_run_exports_a_policy_that_rust_runs_like_sb3(tmp_path, algo):
    config = short_config(tmp_path, "ppo" if algo == "ppo" else "sac")
    if algo == "td3":
        text = config.read_text().replace("[sac]", "[td3]").replace("[sac.policy]", "[td3.policy]")
        text = "\n".join(l for l in text.splitlines() if not l.startswith(("tau", "gradient_steps")))
        config.write_text(text + "\n")
    out = tmp_path / "policy"
    assert train.main(["--algo", algo, "--config", str(config), "--timesteps", "1200", "--seed", "0",
                       "--out", str(out), "--no-progress"]) == 0
    manifest = policy.read_manifest(out)
    assert manifest["algorithm"] == algo
    assert manifest["observation"]["layout_version"] == 2
    assert len(manifest["golden"]) == 4 + 1, "the batch's observations and the zero observation"
    curves = json.loads((out / "curves.json").read_text())
    assert curves["curves"] and curves["best"]["score"] >= 0
    assert (out / "curves.svg").read_text().startswith("<svg")

    # The benchmark runs it (the same code as `valveless bench`, loading and checking the export).
    spec = f"policy:{out}"
    bench = _core.bench_run("step", spec, 1, suite="thesis-v1")
    assert bench["result"]["controller"] == spec
    assert len(bench["trace"]["pump_current_ma"]) == 750

    # From Python through the Controller trait: bitwise the benchmark's commands, and the actions
    # stable-baselines3 takes on the env's observations within float32 rounding.
    from stable_baselines3 import PPO, SAC, TD3
    from stable_baselines3.common.vec_env import VecNormalize

    model = {"ppo": PPO, "sac": SAC, "td3": TD3}[algo].load(out / "checkpoints/best_model.zip", device="cpu")
    stats = VecNormalize.load(str(out / "checkpoints/best_vecnormalize.pkl"), _DummyVec(model))
    # Run to the end like the benchmark (an untrained policy may hit an end stop).
    env = gymnasium.make("valveless/SingleRod-v0", scenario="step", suite="thesis-v1",
                         pump_action="displacement", terminate_on_safety_event=False)
    c = controllers.make(spec, env)
    obs, _ = env.reset(seed=1)
    c.reset()
    commands, gaps = [], []
    for _ in range(300):
        command = c.act(obs)
        sb3_action, _ = model.predict(stats.normalize_obs(obs[None]), deterministic=True)
        gaps.append(abs(float(env.unwrapped.action_of(command)[0]) - float(sb3_action[0, 0])))
        commands.append(command.pump_current_ma)
        obs, *_ = env.step(command)
    np.testing.assert_array_equal(commands, bench["trace"]["pump_current_ma"][:300])
    assert max(gaps) < 1e-4, max(gaps)


class _DummyVec:
    """The spaces VecNormalize.load needs to attach its statistics."""

    def __init__(self, model):
        self.observation_space = model.observation_space
        self.action_space = model.action_space
        self.num_envs = 1
        self.render_mode = None


def test_bad_configs_and_flags_name_the_problem(tmp_path, capsys):
    config = tmp_path / "bad.toml"
    config.write_text('[env]\nscenario = "randomized"\nbogus = 1\n[sac]\n')
    with pytest.raises(SystemExit):
        train.main(["--algo", "sac", "--config", str(config), "--timesteps", "10", "--out", str(tmp_path / "o")])
    assert "bogus" in capsys.readouterr().err
    config.write_text('[env]\nscenario = "randomized"\n[ppo]\n')
    with pytest.raises(SystemExit):
        train.main(["--algo", "sac", "--config", str(config), "--timesteps", "10", "--out", str(tmp_path / "o")])
    assert "no [sac] section" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        train.main(["--algo", "sac", "--config", str(config), "--timesteps", "0", "--out", str(tmp_path / "o")])
    assert "--timesteps" in capsys.readouterr().err
    assert train.parse_seeds("101..105") == [101, 102, 103, 104, 105]
    with pytest.raises(ValueError, match="empty"):
        train.parse_seeds("5..1")


def test_a_broken_export_is_refused_naming_the_file(tmp_path):
    with pytest.raises(ValueError, match="manifest.json"):
        _core.bench_run("step", f"policy:{tmp_path}", 1, suite="thesis-v1")


def test_a_run_is_reproducible_from_its_seed_on_one_thread(tmp_path):
    config = short_config(tmp_path, "sac")
    weights = []
    for k in range(2):
        out = tmp_path / f"run{k}"
        train.main(["--algo", "sac", "--config", str(config), "--timesteps", "700", "--seed", "3",
                    "--out", str(out), "--no-progress"])
        weights.append((out / "policy.safetensors").read_bytes())
    assert weights[0] == weights[1]
