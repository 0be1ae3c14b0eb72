"""Parameter-file values: random values for a few fields of models/srm.toml through from_dict give
an SRMParams or a ParameterError (a ValueError), never another exception."""

from __future__ import annotations

import copy
import tomllib

from hypothesis import event, given
from hypothesis import strategies as st
from srm.twin.params import DEFAULT_PARAMS_PATH, ParameterError, SRMParams, from_dict

from tests.fuzz.conftest import FUZZ

with open(DEFAULT_PARAMS_PATH, "rb") as _fh:
    DEFAULT = tomllib.load(_fh)

FIELDS = [
    ("geometry", "length"),
    ("geometry", "n_chambers"),
    ("simulation", "n_links"),
    ("simulation", "timestep"),
    ("simulation", "compensate_numerical_damping"),
    ("pneumatics", "pressure_max"),
    ("hysteresis", "type"),
    ("hysteresis", "yield_curvature"),
    ("hysteresis", "bw_n"),
    ("hysteresis", "bw_beta"),
    ("hysteresis", "pi_thresholds"),
    ("sensor", "rate"),
]
# what a TOML file can hold (and a few things only a dict can)
SCALARS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-(2**70), 2**70),
    st.integers(-3, 500),
    st.booleans(),
    st.text(max_size=12),
    st.sampled_from(["bouc_wen", "prandtl_ishlinskii", "preisach", ""]),
    st.none(),
)
VALUES = st.one_of(
    SCALARS,
    st.lists(SCALARS, max_size=8),
    st.lists(st.floats(-2, 2), min_size=7, max_size=7),
    st.dictionaries(st.text(max_size=4), SCALARS, max_size=2),
)


@FUZZ
@given(st.lists(st.tuples(st.sampled_from(FIELDS), VALUES), min_size=1, max_size=3))
def test_random_field_values_give_params_or_a_parameter_error(changes):
    data = copy.deepcopy(DEFAULT)
    for (section, key), value in changes:
        data[section][key] = value
    try:
        params = from_dict(data)
    except ParameterError:
        event("refused")
        return
    assert isinstance(params, SRMParams)
    event("accepted")
