"""Calibration CSVs: any bytes give a StaticMap or a StaticMapError (a ValueError) naming it."""

from __future__ import annotations

import tempfile
from pathlib import Path

from hypothesis import event, given
from hypothesis import strategies as st
from srm.sysid.measured_map import StaticMap, StaticMapError, read_static_map_csv

from tests.fuzz.conftest import FUZZ

HEADERS = st.sampled_from(
    [
        "command,x1,branch",
        "moment,x1,branch,hold",
        "command,x1,branch,hold",
        "x1,branch",
        "Command , X1 , Branch",
        "command,moment,x1,branch",
        "command,x1",
    ]
)
NUMBERS = st.one_of(
    st.floats(-3, 3).map(lambda x: f"{x:.4f}"),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.sampled_from(["", "nan", "1e999", "abc", "1_0", " 0.5 ", '"0.5"', "1e9", "0x10"]),
)
HOLDS = st.one_of(
    st.integers(1, 50).map(str),
    st.sampled_from(["0", "-1", "1.5", "1e9", "15000", "15001", "nan", "", "2.0"]),
)
BRANCH = st.sampled_from(["ascending", "descending", " Ascending", "up", ""])


@st.composite
def tables(draw) -> bytes:
    """Mostly well-formed loop tables (so that some parse), with bad fields, comments, BOMs."""
    header = draw(HEADERS)
    ncol = len(header.split(","))
    lines = [draw(st.sampled_from(["", "# a comment", "  "])), header]
    n_up, n_dn = draw(st.integers(2, 6)), draw(st.integers(2, 6))
    for name, n, sign in (("ascending", n_up, 1), ("descending", n_dn, -1)):
        for k in range(n):
            good = [f"{sign * 0.1 * k:.3f}", f"{0.01 * k:.4f}", name, str(k + 1)]
            fields = [
                draw(st.one_of(st.just(good[j % 4]), NUMBERS, BRANCH, HOLDS))
                if draw(st.integers(0, 39)) == 0
                else good[j % 4]
                for j in range(ncol)
            ]
            lines.append(",".join(fields))
    text = "\n".join(lines)
    encoded = text.encode("utf-8")
    prefix = draw(
        st.sampled_from([b"", b"", b"\xef\xbb\xbf", b"\xef\xbb\xbf", b"\xff\xfe", b"\x00"])
    )
    return prefix + encoded


DATA = st.one_of(
    tables(),
    st.binary(max_size=300),
    st.text(max_size=300).map(lambda t: t.encode("utf-8")),
    st.text(alphabet="0123456789.,-#\n\r\"' ascendingdsbrxhol", max_size=300).map(str.encode),
)


@FUZZ
@given(DATA)
def test_any_bytes_give_a_static_map_or_a_static_map_error(data):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "loop.csv"
        path.write_bytes(data)
        try:
            smap = read_static_map_csv(path)
        except StaticMapError as exc:  # a ValueError; any other exception fails the test
            assert str(path) in str(exc)
            event("refused")
            return
    assert isinstance(smap, StaticMap)
    event("read")
