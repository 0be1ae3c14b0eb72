"""The static-map loader: good tables load, bad ones fail with a message naming what is wrong."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from srm.sysid.measured_map import (
    Branch,
    StaticMap,
    StaticMapError,
    load_static_map,
    read_static_map_csv,
    static_map_from_loop,
)

SAMPLE = Path(__file__).resolve().parents[2] / "models" / "data" / "static_map_sample.csv"


def _loop(n: int = 6) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    up = np.linspace(-2.0, 2.0, n)
    x_up = 0.5 * up - 0.05
    x_dn = 0.5 * up + 0.05
    return up, x_up, x_dn


def _write(tmp_path: Path, text: str, name: str = "loop.csv") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _table(rows: list[tuple], header: str = "command,x1,branch") -> str:
    return "\n".join([header, *(",".join(str(v) for v in r) for r in rows)]) + "\n"


def _good_rows() -> list[tuple]:
    up, x_up, x_dn = _loop()
    return [(u, x, "ascending") for u, x in zip(up, x_up, strict=True)] + [
        (u, x, "descending") for u, x in zip(up[::-1], x_dn[::-1], strict=True)
    ]


def test_round_trip_through_csv_keeps_both_branches_in_recorded_order(tmp_path):
    up, x_up, x_dn = _loop()
    smap = StaticMap(
        "command", (Branch("ascending", up, x_up), Branch("descending", up[::-1], x_dn[::-1]))
    )
    path = _write(tmp_path, smap.to_csv(header="a comment\nanother"))
    back = read_static_map_csv(path)
    assert back.input_kind == "command"
    assert [b.name for b in back.branches] == ["ascending", "descending"]
    np.testing.assert_allclose(back.input, smap.input, atol=1e-6)
    np.testing.assert_allclose(back.x1, smap.x1, atol=1e-7)
    assert back.angle_range == pytest.approx(float(x_dn.max() - x_up.min()), abs=1e-6)


def test_moment_column_and_extra_columns_and_case_are_accepted(tmp_path):
    rows = [(u * 0.0075, x, b.upper(), 1.0) for u, x, b in _good_rows()]
    path = _write(tmp_path, "# lab data\n\n" + _table(rows, header="Moment, X1 ,Branch,hold_s"))
    smap = read_static_map_csv(path)
    assert smap.input_kind == "moment"
    # A twin of gain gamma needs the command tau / gamma.
    np.testing.assert_allclose(smap.commands(0.0075)[0], -2.0)


def test_descending_branch_may_come_first(tmp_path):
    rows = _good_rows()
    half = len(rows) // 2
    smap = read_static_map_csv(_write(tmp_path, _table(rows[half:] + rows[:half])))
    assert [b.name for b in smap.branches] == ["descending", "ascending"]


@pytest.mark.parametrize(
    ("header", "missing"),
    [
        ("command,branch", "x1"),
        ("x1,branch", "command or moment"),
        ("command,x1", "branch"),
    ],
)
def test_missing_column_is_named(tmp_path, header, missing):
    cols = header.split(",")
    rows = [tuple(r[["command", "x1", "branch"].index(c)] for c in cols) for r in _good_rows()]
    path = _write(tmp_path, _table(rows, header=header))
    with pytest.raises(StaticMapError, match="missing column") as err:
        read_static_map_csv(path)
    assert repr(missing) in str(err.value)
    assert str(path) in str(err.value)


def test_both_input_columns_is_ambiguous(tmp_path):
    rows = [(u, u * 0.0075, x, b) for u, x, b in _good_rows()]
    path = _write(tmp_path, _table(rows, header="command,moment,x1,branch"))
    with pytest.raises(StaticMapError, match="both 'command' and 'moment'"):
        read_static_map_csv(path)


@pytest.mark.parametrize("only", ["ascending", "descending"])
def test_a_single_branch_is_refused_naming_the_missing_one(tmp_path, only):
    rows = [r for r in _good_rows() if r[2] == only]
    other = "descending" if only == "ascending" else "ascending"
    with pytest.raises(StaticMapError, match=f"only the {only} branch") as err:
        read_static_map_csv(_write(tmp_path, _table(rows)))
    assert other in str(err.value)


def test_non_monotonic_pressure_steps_name_the_line(tmp_path):
    rows = _good_rows()
    rows[3], rows[4] = rows[4], rows[3]  # ascending: ..., 0.4, -0.4, ...
    with pytest.raises(StaticMapError, match="non-monotonic command steps") as err:
        read_static_map_csv(_write(tmp_path, _table(rows)))
    assert "line 6" in str(err.value)  # header is line 1, rows[4] (now 5th row) is line 6
    assert "ascending" in str(err.value)


def test_repeated_command_on_a_branch_is_non_monotonic(tmp_path):
    rows = _good_rows()
    rows[8] = (rows[7][0], rows[8][1], "descending")
    with pytest.raises(StaticMapError, match="descending branch the command must decrease"):
        read_static_map_csv(_write(tmp_path, _table(rows)))


@pytest.mark.parametrize("bad", ["nan", "NaN", "inf", ""])
def test_nan_or_empty_value_names_line_and_column(tmp_path, bad):
    rows = _good_rows()
    rows[2] = (rows[2][0], bad, "ascending")
    with pytest.raises(StaticMapError, match="column 'x1'") as err:
        read_static_map_csv(_write(tmp_path, _table(rows)))
    assert "line 4" in str(err.value)


def test_text_in_a_number_column_is_refused(tmp_path):
    rows = _good_rows()
    rows[1] = ("two bar", rows[1][1], "ascending")
    with pytest.raises(StaticMapError, match="'two bar' is not a number"):
        read_static_map_csv(_write(tmp_path, _table(rows)))


def test_unknown_branch_label_lists_the_allowed_ones(tmp_path):
    rows = _good_rows()
    rows[0] = (rows[0][0], rows[0][1], "up")
    with pytest.raises(StaticMapError, match="allowed values"):
        read_static_map_csv(_write(tmp_path, _table(rows)))


def test_interleaved_branches_are_refused(tmp_path):
    rows = _good_rows()
    rows.append((-2.5, 0.0, "ascending"))
    with pytest.raises(StaticMapError, match="contiguous"):
        read_static_map_csv(_write(tmp_path, _table(rows)))


def test_too_few_points_on_a_branch(tmp_path):
    rows = _good_rows()
    rows = rows[:6] + rows[6:8]
    with pytest.raises(StaticMapError, match="at least 3 points"):
        read_static_map_csv(_write(tmp_path, _table(rows)))


def test_missing_file_and_comment_only_file(tmp_path):
    with pytest.raises(StaticMapError, match="not found"):
        load_static_map(tmp_path / "absent.csv")
    with pytest.raises(StaticMapError, match="no header row"):
        read_static_map_csv(_write(tmp_path, "# nothing here\n\n"))


def test_identification_json_loop_entry(tmp_path):
    up, x_up, x_dn = _loop()
    loop = {"command": up.tolist(), "tau": (0.0075 * up).tolist()}
    loop |= {"x1_ascending": x_up.tolist(), "x1_descending": x_dn.tolist()}
    path = _write(tmp_path, json.dumps({"damping": 1e-5, "loop": loop}), "identification.json")
    smap = load_static_map(path)
    assert smap.input_kind == "command"
    desc = smap.branch("descending")
    np.testing.assert_array_equal(desc.input, up[::-1])  # recorded from the top down
    np.testing.assert_array_equal(desc.x1, x_dn[::-1])


def test_an_edited_identification_json_loop_is_refused(tmp_path):
    from srm.twin.atomic import seal_json

    up, x_up, x_dn = _loop()
    loop = {"command": up.tolist(), "x1_ascending": x_up.tolist(), "x1_descending": x_dn.tolist()}
    sealed = seal_json({"damping": 1e-5, "loop": loop})
    assert load_static_map(_write(tmp_path, json.dumps(sealed), "sealed.json")).x1.size
    sealed["loop"]["x1_ascending"][1] += 1e-3
    with pytest.raises(StaticMapError, match="does not match its content_sha256"):
        load_static_map(_write(tmp_path, json.dumps(sealed), "edited.json"))


def test_identification_json_without_a_loop_or_with_bad_entries(tmp_path):
    path = _write(tmp_path, json.dumps({"damping": 1e-5}), "identification.json")
    with pytest.raises(StaticMapError, match="no 'loop' entry"):
        load_static_map(path)
    up, x_up, _ = _loop()
    with pytest.raises(StaticMapError, match="x1_descending"):
        static_map_from_loop({"command": up.tolist(), "x1_ascending": x_up.tolist()})
    with pytest.raises(StaticMapError, match="equal lengths"):
        static_map_from_loop(
            {"command": up.tolist(), "x1_ascending": x_up.tolist(), "x1_descending": [0.0]}
        )
    bad = {"command": up.tolist(), "x1_ascending": x_up.tolist(), "x1_descending": x_up.tolist()}
    bad["x1_descending"][2] = float("nan")
    with pytest.raises(StaticMapError, match="non-finite"):
        static_map_from_loop(bad)
    with pytest.raises(StaticMapError, match="not valid JSON"):
        load_static_map(_write(tmp_path, "{", "broken.json"))


def test_subsample_keeps_both_ends_of_each_branch():
    up, x_up, x_dn = _loop(11)
    smap = StaticMap(
        "command", (Branch("ascending", up, x_up), Branch("descending", up[::-1], x_dn[::-1]))
    )
    sub = smap.subsample(4)
    for full, part in zip(smap.branches, sub.branches, strict=True):
        assert part.input[0] == full.input[0] and part.input[-1] == full.input[-1]
        assert part.input.size == 4  # indices 0, 4, 8, 10


def test_shipped_sample_is_labelled_synthetic_and_loads():
    header = [line for line in SAMPLE.read_text().splitlines() if line.startswith("#")]
    assert any("SYNTHETIC STAND-IN FOR LAB DATA" in line for line in header)
    smap = load_static_map(SAMPLE)
    assert smap.input_kind == "command"
    up, dn = smap.branch("ascending"), smap.branch("descending")
    assert up.input[0] == dn.input[-1] == -2.0 and up.input[-1] == 2.0
    # Hysteresis: at equal command the descending branch lies above the ascending one.
    mid = np.interp(0.0, dn.input[::-1], dn.x1[::-1]) - np.interp(0.0, up.input, up.x1)
    assert mid > 0.05
