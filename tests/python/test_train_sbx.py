"""The SBX (JAX) training backend end to end: python -m valveless.train --backend sbx → export
of the flax actor → the Rust policy controller loads it (golden vectors from the JAX policy,
within 1e-5) → it runs in the benchmark and from Python, agreeing with the JAX model's actions;
CrossQ's batch renormalization folded into the exported layers; reproducible from the seed."""

import json

import numpy as np
import pytest

from valveless import _core, policy, train, training
from test_train import assert_policy_runs_like_its_model, short_config

SECTIONS = {"sac": "sac", "tqc": "sac", "crossq": "sac", "droq": "sac", "td3": "sac", "ppo": "ppo"}


def sbx_config(tmp_path, algo):
    """A smoke config of an SBX algorithm: the committed SAC (or PPO) config cut down, under the
    algorithm's own section."""
    path = short_config(tmp_path, SECTIONS[algo])
    text = path.read_text().replace('seeds = "9001..9002"', 'seeds = "9001"')
    text = text.replace("every_steps = 600", "every_steps = 400")
    if SECTIONS[algo] != algo:
        text = text.replace("[sac]", f"[{algo}]").replace("[sac.policy]", f"[{algo}.policy]")
    drop = {"crossq": ("tau",), "td3": ("gradient_steps",)}.get(algo, ())
    text = "\n".join(line for line in text.splitlines() if not line.startswith(drop or "\0"))
    out = tmp_path / f"{algo}-sbx.toml"
    out.write_text(text + "\n")
    return out


@pytest.mark.parametrize("algo", ["sac", "tqc", "crossq", "td3", "ppo"])
def test_a_short_sbx_run_exports_a_policy_that_rust_runs_like_jax(tmp_path, algo):
    config = sbx_config(tmp_path, algo)
    out = tmp_path / "policy"
    assert train.main(["--backend", "sbx", "--algo", algo, "--config", str(config), "--timesteps", "800",
                       "--seed", "0", "--out", str(out), "--no-progress"]) == 0
    manifest = policy.read_manifest(out)
    assert manifest["algorithm"] == algo
    assert manifest["training"]["backend"] == "sbx"
    assert {"sbx", "jax", "jaxlib", "flax", "optax"} <= set(manifest["training"]["versions"])
    assert manifest["network"]["layers"] == [[14, 64], [64, 64], [64, 1]], "the same layout as SB3's"
    assert manifest["action"]["squash"] == ("clip" if algo == "ppo" else "tanh")
    assert_policy_runs_like_its_model(out, "sbx", algo, steps=200)


def test_crossq_batch_renormalization_is_folded_into_the_exported_layers(tmp_path):
    """Running statistics far from the identity (mean ±1, variance 0.1…10, scales and shifts),
    so that an export ignoring any of them misses the golden vectors by far more than 1e-5."""
    from stable_baselines3.common.vec_env import VecNormalize

    from valveless.sb3 import VecEnv

    training.backend("sbx").configure(1)
    venv = VecEnv(2, seed=5, num_threads=1, scenario="randomized", pump_action="displacement")
    normalized = VecNormalize(venv)
    model = training.backend("sbx").make_model(
        "crossq", normalized, seed=0, policy={"net_arch": [64, 64], "activation": "relu"}, hyperparameters={})
    rng = np.random.default_rng(0)
    state = model.policy.actor_state
    stats = {k: {**v, "mean": rng.uniform(-1, 1, v["mean"].shape).astype(np.float32),
                 "var": rng.uniform(0.1, 10, v["var"].shape).astype(np.float32)}
             for k, v in state.batch_stats.items()}
    params = dict(state.params)
    for name in [k for k in params if k.startswith("BatchRenorm_")]:
        params[name] = {"scale": rng.uniform(0.5, 2, params[name]["scale"].shape).astype(np.float32),
                        "bias": rng.uniform(-0.5, 0.5, params[name]["bias"].shape).astype(np.float32)}
    model.policy.actor_state = state.replace(params=params, batch_stats=stats)
    obs = np.concatenate([normalized.reset(), rng.normal(0, 1, (6, 14)).astype(np.float32)])
    folded, activation, squash = policy.actor_layers(model)
    unfolded = [(np.asarray(params[f"Dense_{k}"]["kernel"]).T, np.asarray(params[f"Dense_{k}"]["bias"]))
                for k in range(3)]
    jax_actions = policy.golden_actions(model, normalized, obs)
    x = normalized.normalize_obs(obs)
    assert np.abs(policy.forward(folded, activation, squash, x) - jax_actions).max() < 1e-5
    assert np.abs(policy.forward(unfolded, activation, squash, x) - jax_actions).max() > 1e-2
    out = tmp_path / "crossq"
    policy.export(model, normalized, out, name="crossq", observation={
        "layout_version": _core.OBSERVATION_LAYOUT_VERSION,
        "layout": {"preview_steps": 5, "preview_stride": 5, "valve_actions": False},
        "fields": list(venv.observation_names)}, action={"pump_action": "displacement", "valve_actions": False},
        control_period_s=0.02, training={}, golden_observations=obs)
    _core.bench_run("step", f"policy:{out}", 1, suite="thesis-v1")  # the Rust loader's golden check
    venv.close()


def test_an_sbx_run_is_reproducible_from_its_seed_on_one_thread(tmp_path):
    config = sbx_config(tmp_path, "sac")
    weights, scores = [], []
    for k in range(2):
        out = tmp_path / f"run{k}"
        train.main(["--backend", "sbx", "--algo", "sac", "--config", str(config), "--timesteps", "800",
                    "--seed", "3", "--out", str(out), "--no-progress"])
        weights.append((out / "policy.safetensors").read_bytes())
        scores.append([c["eval_score"] for c in json.loads((out / "curves.json").read_text())["curves"]])
    assert len(scores[0]) == 2
    assert scores[0] == scores[1]
    assert weights[0] == weights[1]


def test_backend_and_algorithm_mismatches_name_the_problem(tmp_path, capsys):
    config = sbx_config(tmp_path, "crossq")
    with pytest.raises(SystemExit):
        train.main(["--algo", "crossq", "--config", str(config), "--timesteps", "10", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert "does not train 'crossq'" in err and "--backend sbx" in err
    text = config.read_text().replace("[crossq]", "[crossq]\nbogus_rate = 3")
    config.write_text(text)
    with pytest.raises(SystemExit):
        train.main(["--backend", "sbx", "--algo", "crossq", "--config", str(config), "--timesteps", "10",
                    "--out", str(tmp_path / "o")])
    assert "bogus_rate" in capsys.readouterr().err
    sac = short_config(tmp_path, "sac")
    sac.write_text(sac.read_text().replace("[sac.policy]", "[sac.policy]\nlayer_norm = true"))
    with pytest.raises(SystemExit):
        train.main(["--algo", "sac", "--config", str(sac), "--timesteps", "10", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert "layer_norm" in err and "sb3 backend" in err


def test_droq_is_sac_with_the_papers_critic_regularization_on_record(tmp_path):
    config = train.load_config(sbx_config(tmp_path, "droq"), "droq", "sbx")
    assert config["policy"]["dropout_rate"] == 0.01 and config["policy"]["layer_norm"] is True
    assert config["backend"] == "sbx"
    kwargs = training.backend("sbx").policy_kwargs("droq", config["policy"])
    assert kwargs["dropout_rate"] == 0.01 and kwargs["layer_norm"] is True
