"""Classical controllers from Python: valveless.controllers.make."""

import gymnasium
import numpy as np
import pytest

import valveless  # noqa: F401  (registers the env)
from valveless import controllers


def test_every_registered_controller_runs_in_a_gymnasium_loop():
    env = gymnasium.make("valveless/SingleRod-v0", scenario="motor-speed-step", valve_actions=True)
    for spec in ["p", "pd", "sp", "adaptive", "hybrid", "p+vl", "adaptive+vl"]:
        if spec.split("+")[0] not in controllers.names():
            continue
        c = controllers.make(spec, env)
        obs, _ = env.reset(seed=1)
        c.reset()
        for _ in range(100):
            action = c.act(obs)
            assert env.action_space.contains(action), (spec, action)
            obs, _, terminated, truncated, _ = env.step(action)
            assert not terminated, spec
        assert c.name == spec


def test_adaptive_tracks_better_than_p_through_the_observation():
    # The observation carries what the controllers need: tracking through it must work.
    env = gymnasium.make("valveless/SingleRod-v0", scenario="motor-speed-step")

    def rms(spec):
        c = controllers.make(spec, env)
        obs, _ = env.reset(seed=2)
        c.reset()
        names = env.unwrapped.observation_names
        i = names.index("error")
        errors = []
        for _ in range(1500):
            obs, _, terminated, truncated, _ = env.step(c.act(obs))
            errors.append(float(obs[i]))
            if terminated or truncated:
                break
        return float(np.sqrt(np.mean(np.square(errors))))

    assert rms("adaptive") < 0.6 * rms("p")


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
    c = controllers.make("p", env)
    with pytest.raises(ValueError, match="entries"):
        c.act(np.zeros(3, dtype=np.float32))
    obs, _ = env.reset(seed=0)
    obs[0] = np.nan
    with pytest.raises(ValueError, match="finite"):
        c.act(obs)
    with pytest.raises(TypeError):
        controllers.make("p", gymnasium.make("CartPole-v1"))
