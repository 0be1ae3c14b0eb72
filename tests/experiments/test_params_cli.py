"""Layered parameters (a partial --params file, --set), the profile checks of srm track and srm
record (a DIR of --quick is refused by a default run and the other way round), and what a job
prints: stage headers and the closing summary of the files it wrote and its headline numbers."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from srm.experiments import files
from srm.experiments.cli import build_parser, load_common_params, main
from srm.experiments.progress import snapshot, stage, summary
from srm.twin.params import DEFAULT_PARAMS_PATH, ParameterError, dump_toml, load_params

from tests.experiments.test_files import _checkpoints, _edit, _identification, _write


@pytest.fixture(scope="module")
def default():
    return load_params()


# --- layered parameters --------------------------------------------------------------------------
def test_a_partial_file_changes_only_its_values(tmp_path, default):
    path = tmp_path / "stiffer.toml"
    path.write_text("[material]\nyoungs_modulus = 6e5\n\n[simulation]\nn_links = 10\n")
    p = load_params(path)
    assert p.material.youngs_modulus == 6e5 and p.simulation.n_links == 10
    assert p == default.replace(material={"youngs_modulus": 6e5}, simulation={"n_links": 10})
    assert p.digest() != default.digest()


def test_a_partial_file_equal_to_the_defaults_has_the_default_digest(tmp_path, default):
    path = tmp_path / "same.toml"
    path.write_text(f"[material]\nyoungs_modulus = {default.material.youngs_modulus!r}\n")
    assert load_params(path).digest() == default.digest()
    empty = tmp_path / "empty.toml"
    empty.write_text("# nothing to change\n")
    assert load_params(empty).digest() == default.digest()
    full = tmp_path / "full.toml"  # a complete file still works
    full.write_text(dump_toml(default))
    assert load_params(full).digest() == default.digest()
    assert load_params(DEFAULT_PARAMS_PATH).digest() == default.digest()


def test_set_applies_after_the_file_as_toml_values_or_bare_words(tmp_path, default):
    path = tmp_path / "p.toml"
    path.write_text("[material]\nyoungs_modulus = 6e5\n")
    p = load_params(
        path,
        sets=[
            "material.youngs_modulus=7e5",
            'hysteresis.type="prandtl_ishlinskii"',
            "sensor.angle_noise=0",
            "simulation.compensate_numerical_damping=false",
        ],
    )
    assert p.material.youngs_modulus == 7e5  # --set wins over the file
    assert p.hysteresis.type == "prandtl_ishlinskii"
    assert p.sensor.angle_noise == 0.0 and p.simulation.compensate_numerical_damping is False
    assert load_params(sets=["hysteresis.type=none"]).hysteresis.type == "none"
    same = load_params(sets=[f"geometry.length={default.geometry.length!r}"])
    assert same.digest() == default.digest()


def test_set_on_the_command_line_is_repeatable_and_resolved(tmp_path, default):
    argv = ["track", "--out", str(tmp_path), "--set", "material.youngs_modulus=6e5"]
    argv += ["--set", "hysteresis.type=prandtl_ishlinskii"]
    args = build_parser("track").parse_args(argv)
    p = load_common_params(args)
    assert p == default.replace(
        material={"youngs_modulus": 6e5}, hysteresis={"type": "prandtl_ishlinskii"}
    )


@pytest.mark.parametrize(
    ("where", "named", "allowed"),
    [
        ("--set material.foo=1", "material.foo", "youngs_modulus"),
        ("--set mat.youngs_modulus=1", "'mat'", "geometry"),
        ("file:[material]\nfoo = 1\n", "material.foo", "youngs_modulus"),
        ("file:[materials]\nyoungs_modulus = 1\n", "'materials'", "hysteresis"),
    ],
)
def test_an_unknown_section_or_key_is_refused_naming_it_and_the_allowed_ones(
    tmp_path, where, named, allowed
):
    if where.startswith("file:"):
        path = tmp_path / "bad.toml"
        path.write_text(where[5:])
        call = {"path": path}
    else:
        call = {"sets": [where.removeprefix("--set ")]}
    with pytest.raises(ParameterError) as err:
        load_params(**call)
    assert named in str(err.value) and allowed in str(err.value)


def test_a_malformed_set_is_refused():
    with pytest.raises(ParameterError, match=r"SECTION\.KEY=VALUE"):
        load_params(sets=["material.youngs_modulus"])
    with pytest.raises(ParameterError, match="not a TOML value"):
        load_params(sets=["hysteresis.bw_beta=[1, 2"])
    with pytest.raises(ParameterError, match="out of range"):
        load_params(sets=["material.youngs_modulus=1e20"])


def test_srm_prints_one_error_line_for_an_unknown_key(tmp_path, capsys):
    assert main(["track", "--out", str(tmp_path), "--set", "material.foo=1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("srm track: error: "), err
    assert "material.foo" in err[0] and "youngs_modulus" in err[0]


# --- consistent stages: the profile of DIR -------------------------------------------------------
def _dir(out: Path, params, *, quick: bool) -> Path:
    """A DIR as srm identify + srm train leave it (small stand-ins), with the profile ``quick``."""
    _write(out, _edit(_identification(params), "meta.quick", quick))
    _checkpoints(out, params)
    (out / files.TRAINING).write_text(json.dumps({"quick": quick, "params_digest": "x"}))
    return out


def _error(capsys, command: str) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"srm {command}: error: "), err
    return err[0]


@pytest.mark.parametrize("command", ["track", "record"])
def test_a_quick_dir_is_refused_by_a_default_run_naming_both(tmp_path, default, capsys, command):
    out = _dir(tmp_path, default, quick=True)
    assert main([command, "--out", str(out)]) == 2
    err = _error(capsys, command)
    assert "with --quick" in err and "this run is the default profile" in err
    assert "pass --quick" in err
    assert not (out / files.RESULTS_JSON).exists() and not (out / files.RECORDING).exists()


@pytest.mark.parametrize("command", ["track", "record"])
def test_a_default_dir_is_refused_by_a_quick_run(tmp_path, default, capsys, command):
    out = _dir(tmp_path, default, quick=False)
    assert main([command, "--out", str(out), "--quick"]) == 2
    err = _error(capsys, command)
    assert "with the default profile" in err and "this run is the quick profile" in err
    assert "drop --quick" in err


def test_estimators_of_another_profile_are_refused(tmp_path, default):
    out = _dir(tmp_path, default, quick=False)
    (out / files.TRAINING).write_text(json.dumps({"quick": True}))
    files.load_identification(out, default, quick=False)  # the identification matches
    with pytest.raises(ValueError, match=f"{out} was trained with --quick"):
        files.load_estimators(out, default, quick=False)
    assert set(files.load_estimators(out, default)) == set(files.BANDS)  # no profile asked


def test_srm_record_on_an_empty_dir_refuses_like_track(tmp_path, capsys):
    assert main(["record", "--out", str(tmp_path), "--quick"]) == 2
    err = _error(capsys, "record")
    assert f"run `srm identify --out {tmp_path} --quick` first" in err
    assert not (tmp_path / files.IDENTIFICATION).exists()


def test_srm_record_refuses_other_parameters_instead_of_identifying_again(
    tmp_path, default, capsys
):
    out = _dir(tmp_path, default, quick=True)
    before = (out / files.IDENTIFICATION).read_bytes()
    assert main(["record", "--out", str(out), "--quick", "--set", "material.damping=0.2"]) == 2
    assert "made from parameters" in _error(capsys, "record")
    assert (out / files.IDENTIFICATION).read_bytes() == before


# --- what a job prints ---------------------------------------------------------------------------
def test_a_stage_prints_its_header_and_elapsed_time(capsys):
    with stage("identify (paper II.C): static sweep, free decay"):
        pass
    out = capsys.readouterr().out.splitlines()
    assert out[0] == "== identify (paper II.C): static sweep, free decay =="
    assert out[1].startswith("   done in ") and out[1].endswith(" s")


def test_the_summary_lists_the_files_written_and_the_headlines(tmp_path, capsys):
    (tmp_path / "old.json").write_text("{}")
    (tmp_path / ".srm.lock").write_text("")
    before = snapshot(tmp_path)
    (tmp_path / "new.json").write_text("{}")
    (tmp_path / "estimators").mkdir()
    (tmp_path / "estimators" / "low_omega.pt").write_bytes(b"x")
    summary("track", tmp_path, before, elapsed=3.0, headlines=["reduction 40.0% (paper 46.1%)"])
    out = capsys.readouterr().out
    assert "== srm track: done in 3.0 s ==" in out
    assert "wrote 2 file(s):" in out
    assert f"  {tmp_path / 'new.json'}\n" in out
    assert f"  {tmp_path / 'estimators' / 'low_omega.pt'}\n" in out
    assert f"kept from an earlier run in {tmp_path}: old.json" in out
    assert ".srm.lock" not in out
    assert "  reduction 40.0% (paper 46.1%)" in out


def test_track_headlines_give_each_reduction_and_each_finding_status():
    from srm.experiments.track import RUNS, findings, headlines, reduction

    tables = {
        key: {s: {"step": 0.15, "sine": 0.06, "all": 0.11} for s in schemes}
        for key, _, schemes in RUNS
    }
    tables["ki_4"]["multi_modal"]["sine"] = 0.03
    tables["ki_10"]["high_omega"]["step"] = math.inf
    results = {
        "reductions": {
            f"multi_modal_vs_baseline_sine_{k}": reduction(0.03, tables[k]["baseline"]["sine"])
            for k in ("ki_4", "ki_10")
        },
        "findings": findings(tables),
        "diverged": [],
    }
    lines = headlines(results)
    assert lines[0] == (
        "multi-modal sine RMSE reduction against the baseline at k_I = 4: 50.0% (paper 46.1%)"
    )
    assert len(lines) == 2 + len(results["findings"])
    assert lines[2].startswith("[reproduced] multi-modal (k_I = 4) cuts the sine RMSE")
    assert any(line.startswith("[failed] the high-omega scheme") for line in lines)


@pytest.mark.slow
def test_srm_identify_prints_headers_and_the_files_it_wrote(tmp_path, capsys):
    out = tmp_path / "id"
    assert main(["identify", "--out", str(out), "--quick", "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "== identify (paper II.C, quick profile): static sweep of" in printed
    assert "== srm identify: done in " in printed
    assert f"  {out / files.IDENTIFICATION}\n" in printed
    assert f"  {out / files.FIG_LOOP}\n" in printed
    assert "hat D = " in printed
