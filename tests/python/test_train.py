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
from valveless import _core, controllers, policy, train, training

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
    assert manifest["observation"]["layout_version"] == 3
    assert len(manifest["golden"]) == 4 + 1, "the batch's observations and the zero observation"
    curves = json.loads((out / "curves.json").read_text())
    assert curves["curves"] and curves["best"]["score"] >= 0
    assert (out / "curves.svg").read_text().startswith("<svg")

    assert_policy_runs_like_its_model(out, "sb3", algo)


def assert_policy_runs_like_its_model(out, backend, algo, steps=300):
    """The benchmark runs the export ``out`` (the same code as `valveless bench`, loading it and
    checking its golden vectors); from Python through the Controller trait it gives bitwise the
    benchmark's commands, and the actions the trained model (SB3's or SBX's, reloaded from its
    checkpoint) takes on the env's observations within float32 rounding."""
    spec = f"policy:{out}"
    bench = _core.bench_run("step", spec, 1, suite="thesis-v1")
    assert bench["result"]["controller"] == spec
    assert len(bench["trace"]["pump_current_ma"]) == 750

    from stable_baselines3.common.vec_env import VecNormalize

    model = training.backend(backend).load_model(algo, out / "checkpoints/best_model.zip")
    stats = VecNormalize.load(str(out / "checkpoints/best_vecnormalize.pkl"), _DummyVec(model))
    # Run to the end like the benchmark (an untrained policy may hit an end stop).
    env = gymnasium.make("valveless/SingleRod-v0", scenario="step", suite="thesis-v1",
                         pump_action="displacement", terminate_on_safety_event=False)
    c = controllers.make(spec, env)
    obs, _ = env.reset(seed=1)
    c.reset()
    commands, gaps = [], []
    for _ in range(steps):
        command = c.act(obs)
        model_action, _ = model.predict(stats.normalize_obs(obs[None]), deterministic=True)
        gaps.append(abs(float(env.unwrapped.action_of(command)[0]) - float(model_action[0, 0])))
        commands.append(command.pump_current_ma)
        obs, *_ = env.step(command)
    np.testing.assert_array_equal(commands, bench["trace"]["pump_current_ma"][:steps])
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


def _strings(value):
    if isinstance(value, dict):
        for v in value.values():
            yield from _strings(v)
    elif isinstance(value, list):
        for v in value:
            yield from _strings(v)
    elif isinstance(value, str):
        yield value


@pytest.mark.parametrize("name", sorted(p.parent.name for p in (ROOT / "policies").glob("*/manifest.json")))
def test_committed_policies_name_no_path_of_the_machine_they_were_trained_on(name):
    directory = ROOT / "policies" / name
    manifest = policy.read_manifest(directory)
    absolute = [s for s in _strings(manifest) if s.startswith("/")]
    assert not absolute, absolute
    config = manifest["training"]["config"]
    assert (ROOT / config["env"]["scenario"]).is_file(), "recorded relative to the repository's root"
    text = (directory / "config.toml").read_text()
    assert '"/' not in text
    assert f'scenario = "{config["env"]["scenario"]}"' in text


def test_records_make_paths_inside_the_repository_relative_to_its_root(tmp_path):
    inside = ROOT / "policies/configs/training.toml"
    assert train.portable(str(inside)) == "policies/configs/training.toml"
    assert train.portable({"env": {"scenario": str(inside), "num_envs": 8}, "seeds": [str(inside)]}) == {
        "env": {"scenario": "policies/configs/training.toml", "num_envs": 8},
        "seeds": ["policies/configs/training.toml"],
    }
    outside = tmp_path / "training.toml"
    assert train.portable(str(outside)) == str(outside), "a path outside any checkout stays as it is"
    assert train.portable("randomized") == "randomized"
    command = train._portable_command(["python -m valveless.train", "--config", str(ROOT / "policies/configs/sac.toml"),
                                       f"--out={ROOT / 'runs/x'}"])
    assert command == "python -m valveless.train --config policies/configs/sac.toml --out=runs/x"
    # load_config resolves to absolute paths for the run; the record is portable.
    config = train.load_config(ROOT / "policies/configs/sac.toml", "sac")
    assert Path(config["env"]["scenario"]).is_absolute()
    assert train.portable(config)["env"]["scenario"] == "policies/configs/training.toml"
    assert 'scenario = "policies/configs/training.toml"' in train._toml_of(train.portable(config))


def _unmet(*args):
    import subprocess
    import sys

    run = subprocess.run([sys.executable, str(ROOT / "scripts/unmet-requirements"), *args],
                         capture_output=True, text=True, check=False)
    return run.returncode, run.stdout.split(), run.stderr


def test_unmet_requirements_reports_pinned_packages_installed_at_another_version(tmp_path):
    constraints = tmp_path / "constraints.txt"
    constraints.write_text(f"# the stack\nnumpy=={np.__version__}\ngymnasium==0.0.1  # not installed at that\n"
                           "not-a-package-here==1.0\n")
    status, unmet, _ = _unmet("--extra", "train", "--constraints", str(constraints))
    assert status == 0
    assert "gymnasium==0.0.1" in unmet, "installed at another version: its pin is printed"
    assert not any(u.startswith("numpy") for u in unmet), "installed at the pin"
    assert "not-a-package-here==1.0" not in unmet, "not installed, not required: pip brings it in if needed"
    constraints.write_text("numpy>=1\n")
    status, _, err = _unmet("--extra", "train", "--constraints", str(constraints))
    assert status != 0 and "not a pin" in err and "constraints.txt:1" in err


def test_the_setup_pins_the_training_stack_the_committed_policies_record():
    pins = dict(line.split("==") for line in (ROOT / "constraints.txt").read_text().splitlines()
                if line and not line.startswith("#"))
    assert {"torch", "stable-baselines3", "gymnasium", "numpy"} <= set(pins)
    for manifest in (ROOT / "policies").glob("*/manifest.json"):
        recorded = json.loads(manifest.read_text())["training"]["versions"]
        assert recorded["torch"].split("+")[0] == pins["torch"], manifest
        assert recorded["stable_baselines3"] == pins["stable-baselines3"], manifest
        assert recorded["numpy"] == pins["numpy"], manifest
    for script in ("scripts/setup-python", "scripts/train-policies"):
        text = (ROOT / script).read_text()
        assert "--constraints constraints.txt" in text and "-c constraints.txt" in text, script


def test_the_version_check_names_each_library_that_differs_from_the_training(tmp_path, capsys):
    from valveless import training
    from valveless.training import __main__ as check

    for name, versions in (("same", training.versions("sb3")),
                           ("older", {**training.versions("sb3"), "torch": "2.0.0", "numpy": "1.0"})):
        (tmp_path / name).mkdir()
        manifest = json.loads((ROOT / "policies/ppo-vl/manifest.json").read_text())
        manifest["training"]["versions"] = versions
        (tmp_path / name / "manifest.json").write_text(json.dumps(manifest))
    assert check.main([str(tmp_path / "same"), str(tmp_path / "older")]) == 0
    out = capsys.readouterr().out.splitlines()
    assert "are those of its training" in out[0]
    assert "differ" in out[1] and "torch" in out[1] and "(trained with 2.0.0)" in out[1] and "numpy" in out[1]
    assert "gymnasium" not in out[1]
    assert check.main(["--strict", str(tmp_path / "older")]) == 1
    assert check.main(["--strict", str(tmp_path / "same")]) == 0
    assert check.main(["--strict", str(tmp_path / "missing")]) == 1
    assert "cannot read" in capsys.readouterr().err


def test_time_to_policy_scores_snapshots_at_its_marks_against_the_baselines(tmp_path):
    """A short run: snapshots at wall-clock marks on the training's own core, each scored on
    thesis-v1 seeds 101…105 beside adaptive+vl and hybrid+vl, the first passes reported."""
    import subprocess
    import sys

    config = short_config(tmp_path, "ppo")
    out, report = tmp_path / "ttp", tmp_path / "ttp.json"
    run = subprocess.run([sys.executable, str(ROOT / "scripts/time-to-policy"), "ppo", "--config", str(config),
                          "--marks", "4,8", "--out", str(out), "--json", str(report)],
                         capture_output=True, text=True, check=False, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    result = json.loads(report.read_text())
    assert set(result["baselines"]) == {"adaptive+vl", "hybrid+vl"}
    assert result["seeds"] == [101, 102, 103, 104, 105] and result["suite"] == "thesis-v1"
    points = result["points"]
    assert points and points[-1]["mark_s"] == 8
    assert sorted(m for p in points for m in p["passed_marks_s"]) == [4, 8], "every mark, once"
    for point in points:
        assert point["training_s"] >= point["mark_s"]
        assert 0 <= point["current_score"] <= 100
        manifest = policy.read_manifest(point["current"])
        assert manifest["training"]["trained_timesteps"] == point["timesteps"] > 0
    assert len(result["summary"]) == 4
    for spec, baseline in result["baselines"].items():
        assert f"{spec}: {baseline['score']:.1f}" in run.stdout
    assert "| mark s |" in run.stdout
    with pytest.raises(subprocess.CalledProcessError):
        subprocess.run([sys.executable, str(ROOT / "scripts/time-to-policy"), "ppo", "--config", str(config),
                        "--out", str(out)], capture_output=True, check=True, timeout=60)
