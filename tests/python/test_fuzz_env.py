"""Fuzzing the Python boundary (DESIGN §4, "Bad input"): the constructor arguments and the
``step`` actions of ``SingleRodEnv`` and ``SingleRodVectorEnv``, drawn by hypothesis.

Every input either works or raises one of the package's exceptions (or ``TypeError`` for a
wrong type of scenario, suite or preset, ``OSError`` for a scenario file that cannot be read)
with a message that names the argument; none kills or hangs the interpreter, and the
environment still resets and steps afterwards. The budget is bounded (``max_examples``) so the
file runs in seconds; ``pytest --hypothesis-show-statistics`` prints how many inputs were tried.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import valveless
from valveless import SingleRodEnv, SingleRodVectorEnv, _core

#: What a bad constructor argument may raise.
ARGUMENT_ERRORS = (valveless.ConfigError, valveless.InvalidInputError, TypeError, OSError)

# No example database: the tests write nothing into the source tree.
FUZZ = settings(
    max_examples=150, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow]
)

junk = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(2**70), 2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12),
    st.binary(max_size=4),
    st.lists(st.integers(-5, 5), max_size=3),
    st.dictionaries(st.text(max_size=4), st.integers(-5, 5), max_size=2),
)


def junk_but_large_valid_counts(small: int, high: int):
    """Junk without the integers in (small, high]: valid counts that would build a large batch
    (memory and time), which the limits tests of ``test_vector.py`` check on their own."""
    return junk.filter(lambda v: not (type(v) is int and small < v <= high))


weights = st.dictionaries(
    st.one_of(st.sampled_from(sorted(_core.DEFAULT_REWARD_WEIGHTS)), st.text(max_size=6)),
    st.one_of(st.floats(allow_nan=True, allow_infinity=True), junk),
    max_size=3,
)

ENV_ARGUMENTS = {
    "scenario": st.one_of(
        st.sampled_from(valveless.scenario_names()),
        st.dictionaries(st.text(max_size=6), junk, max_size=3),
        junk,
    ),
    "suite": st.one_of(st.sampled_from(["thesis-v1", "robustness-v1"]), junk),
    "preset": st.one_of(st.sampled_from(valveless.preset_names()), junk),
    "control_rate_hz": st.one_of(st.floats(0.5, 2e4), junk),
    "preview_steps": st.one_of(st.integers(0, 2 * _core.MAX_PREVIEW_STEPS), junk),
    "preview_stride": st.one_of(st.integers(0, 10**7), junk),
    "pump_action": st.one_of(st.sampled_from(["current", "displacement"]), junk),
    "valve_actions": st.one_of(st.booleans(), junk),
    "reward_weights": st.one_of(weights, junk),
    "terminate_on_safety_event": st.one_of(st.booleans(), junk),
    "render_mode": st.one_of(st.sampled_from([None, "rgb_array", "human"]), junk),
}

VECTOR_ARGUMENTS = {
    "num_envs": st.one_of(
        st.integers(1, 4),
        st.integers(_core.MAX_NUM_ENVS + 1, 2**70),
        junk_but_large_valid_counts(4, _core.MAX_NUM_ENVS),
    ),
    "num_threads": st.one_of(
        st.integers(0, 2),
        st.integers(_core.MAX_NUM_THREADS + 1, 2**70),
        junk_but_large_valid_counts(2, _core.MAX_NUM_THREADS),
    ),
    "autoreset_mode": st.one_of(st.sampled_from([*AutoresetMode, "next-step", "same_step"]), junk),
    "include_info": st.one_of(st.booleans(), junk),
    "max_episode_steps": st.one_of(st.integers(1, 10**6), junk),
    "control_rate_hz": ENV_ARGUMENTS["control_rate_hz"],
    "preview_steps": ENV_ARGUMENTS["preview_steps"],
    "scenario": ENV_ARGUMENTS["scenario"],
}


@st.composite
def arguments(draw, table: dict[str, Any]) -> dict[str, Any]:
    """One or two arguments of ``table``, each with a drawn value."""
    names = draw(st.lists(st.sampled_from(sorted(table)), min_size=1, max_size=2, unique=True))
    return {name: draw(table[name]) for name in names}


def names_the_argument(message: str, kwargs: dict[str, Any]) -> bool:
    """The message names one of the arguments, or the scenario file it could not read."""
    if any(name in message for name in kwargs):
        return True
    scenario = kwargs.get("scenario")
    return isinstance(scenario, str) and scenario in message


def build_or_reject(make, kwargs: dict[str, Any]):
    """``make(**kwargs)``, or None after checking the exception it raised."""
    try:
        return make(**kwargs)
    except ARGUMENT_ERRORS as e:
        assert names_the_argument(str(e), kwargs), f"{type(e).__name__} for {kwargs!r}: {e}"
        return None


def steps_from_a_reset(env, action) -> None:
    """The environment works: a seeded reset, then one valid step."""
    env.reset(seed=1)
    out = env.step(action)
    assert np.all(np.isfinite(out[1]))


@FUZZ
@given(kwargs=arguments(ENV_ARGUMENTS))
def test_env_constructor_arguments_work_or_raise_an_error_naming_them(kwargs):
    env = build_or_reject(SingleRodEnv, kwargs)
    if env is not None:
        steps_from_a_reset(env, np.zeros(env.action_space.shape, np.float32))
        env.close()


@FUZZ
@given(kwargs=arguments(VECTOR_ARGUMENTS))
def test_vector_env_constructor_arguments_work_or_raise_an_error_naming_them(kwargs):
    envs = build_or_reject(SingleRodVectorEnv, kwargs)
    if envs is not None:
        steps_from_a_reset(envs, np.zeros(envs.action_space.shape, np.float32))


def action_values(shape_of_valid: tuple[int, ...]):
    """Arrays of many dtypes and shapes (NaN, inf and huge values included), the valid shape
    with any float32 or float64 values, lists, scalars, None, strings, dicts and commands."""
    dtypes = st.sampled_from(
        [np.float16, np.float32, np.float64, np.int8, np.int64, np.uint8, np.bool_, np.complex64, np.str_]
    )
    return st.one_of(
        hnp.arrays(dtypes, hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=3)),
        hnp.arrays(st.sampled_from([np.float32, np.float64]), shape_of_valid),
        st.lists(st.one_of(st.floats(), st.integers(-(2**70), 2**70), st.none(), st.text(max_size=3)), max_size=4),
        st.lists(st.lists(st.floats(), max_size=2), max_size=3),
        junk,
        st.builds(valveless.Command, st.floats(), st.floats(), st.floats()),
    )


def step_or_reject(env, action, name: str) -> None:
    """One step with ``action``: it works (and the episode is reset if it ended) or raises an
    ``InvalidInputError`` naming ``name`` (or the command field at fault)."""
    try:
        obs, reward, terminated, truncated, _ = env.step(action)
    except valveless.InvalidInputError as e:
        fields = (name, "pump_current_ma", "valve_a", "valve_b")
        assert any(f in str(e) for f in fields), f"{action!r}: {e}"
        return
    assert np.all(np.isfinite(reward)) and np.all(np.isfinite(obs))
    if np.any(terminated) or np.any(truncated):
        env.reset(seed=2)


def test_env_step_actions_work_or_raise_an_invalid_input_error_and_the_env_still_steps():
    env = SingleRodEnv()
    env.reset(seed=0)
    valid = np.zeros(1, np.float32)

    @settings(max_examples=400, deadline=None, database=None)
    @given(action=action_values((1,)))
    def step(action):
        step_or_reject(env, action, "action")
        step_or_reject(env, valid, "action")

    step()
    steps_from_a_reset(env, valid)


def test_vector_env_step_actions_work_or_raise_an_invalid_input_error_and_the_batch_still_steps():
    envs = SingleRodVectorEnv(3, autoreset_mode=AutoresetMode.SAME_STEP, num_threads=1)
    envs.reset(seed=0)
    valid = np.zeros((3, 1), np.float32)

    @settings(max_examples=250, deadline=None, database=None)
    @given(actions=action_values((3, 1)))
    def step(actions):
        step_or_reject(envs, actions, "actions")
        step_or_reject(envs, valid, "actions")

    step()
    steps_from_a_reset(envs, valid)
