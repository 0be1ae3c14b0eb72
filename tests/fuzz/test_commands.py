"""Commands: random objects are held (real and finite) or refused with ValueError/TypeError."""

from __future__ import annotations

import decimal
import fractions
import math

import numpy as np
import pytest
from hypothesis import event, given
from hypothesis import strategies as st
from srm.learn import env as srm_env
from srm.twin.batch import BatchTwin
from srm.twin.params import load_params
from srm.twin.twin import Twin

from tests.fuzz.conftest import FUZZ

REALS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(width=32).map(np.float32),
    st.floats(allow_nan=True, allow_infinity=True).map(np.float64),
    st.integers(-(2**70), 2**70),
    st.integers(-5, 5).map(np.int64),
    st.floats(-5, 5).map(np.array),  # 0-d arrays
    st.fractions(max_denominator=100),
)
OTHERS = st.one_of(
    st.booleans(),
    st.booleans().map(np.bool_),
    st.text(max_size=10),
    st.floats(-5, 5).map(str),
    st.binary(max_size=5),
    st.none(),
    st.complex_numbers(max_magnitude=5),
    st.decimals(allow_nan=True),
    st.lists(st.floats(-5, 5), max_size=3),
    st.floats(-5, 5).map(lambda x: np.array([x])),
    st.dictionaries(st.text(max_size=2), st.integers(), max_size=2),
)
COMMANDS = REALS | OTHERS


def is_finite_real(x: object) -> bool:
    if isinstance(x, bool | np.bool_ | decimal.Decimal):
        return False
    if isinstance(x, np.ndarray):
        return x.ndim == 0 and x.dtype.kind in "fiu" and math.isfinite(float(x))
    if isinstance(x, int | float | np.floating | np.integer | fractions.Fraction):
        try:
            return math.isfinite(float(x))
        except OverflowError:
            return False
    return False


@pytest.fixture(scope="module")
def twin() -> Twin:
    t = Twin(load_params(), seed=0)
    t.reset()
    return t


@pytest.fixture(scope="module")
def batch() -> BatchTwin:
    b = BatchTwin(load_params(), seeds=[0, 1, 2])
    b.reset()
    return b


@pytest.fixture(scope="module")
def task_physics():
    environment = srm_env.load(seed=0)
    environment.reset()
    return environment.task, environment.physics


@FUZZ
@given(COMMANDS)
def test_twin_step_holds_finite_reals_and_refuses_the_rest(twin, command):
    ctrl = twin.data.ctrl.copy()
    if is_finite_real(command):
        m = twin.step(command)
        assert math.isfinite(m.x1) and math.isfinite(m.x2)
        event("held")
    else:
        with pytest.raises((ValueError, TypeError)):
            twin.step(command)
        assert np.array_equal(twin.data.ctrl, ctrl)  # nothing set
        event("refused")


@FUZZ
@given(st.lists(COMMANDS, min_size=3, max_size=3))
def test_batch_step_validates_every_command_before_it_sets_any(batch, commands):
    ctrl = batch.ctrl.copy()
    if all(is_finite_real(c) for c in commands):
        x1, x2 = batch.step(commands)
        assert np.all(np.isfinite(x1)) and np.all(np.isfinite(x2))
        event("held")
    else:
        with pytest.raises((ValueError, TypeError)):
            batch.step(commands)
        assert np.array_equal(batch.ctrl, ctrl)
        event("refused")


def env_action_ok(action: object) -> bool:
    """An action of shape (1,) or () whose one entry is a finite real number."""
    if isinstance(action, list):
        return len(action) == 1 and is_finite_real(action[0])
    if isinstance(action, np.ndarray) and action.shape == (1,):
        return is_finite_real(action[0])
    return is_finite_real(action)


@FUZZ
@given(COMMANDS)
def test_env_action_is_clipped_when_finite_and_refused_otherwise(task_physics, action):
    task, physics = task_physics
    if env_action_ok(action):
        task.before_step(action, physics)
        assert abs(physics.command) <= task.command_limit
        event("held")
    else:
        with pytest.raises((ValueError, TypeError)):
            task.before_step(action, physics)
        event("refused")
