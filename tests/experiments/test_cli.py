"""The srm command: Ctrl-C and a diverged twin in one line, one writer per DIR, MuJoCo's log."""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import textwrap

import mujoco
import numpy as np
import pytest
from srm.experiments import cli, train
from srm.experiments.lock import LOCK_NAME, OutputDirLocked, output_lock


def _patch_run(monkeypatch, job) -> None:
    """Replace ``srm train``'s job (main imports the module and calls its run)."""
    monkeypatch.setattr(train, "run", job)


def _stderr_lines(capsys) -> list[str]:
    return capsys.readouterr().err.splitlines()


def test_ctrl_c_is_one_line_and_status_130(tmp_path, monkeypatch, capsys):
    def job(args: argparse.Namespace) -> int:
        raise KeyboardInterrupt

    _patch_run(monkeypatch, job)
    assert cli.main(["train", "--out", str(tmp_path)]) == 130
    assert _stderr_lines(capsys) == ["srm train: interrupted"]
    assert not (tmp_path / LOCK_NAME).exists()


def test_sigterm_is_one_line_and_status_143(tmp_path, monkeypatch, capsys):
    def job(args: argparse.Namespace) -> int:
        os.kill(os.getpid(), signal.SIGTERM)  # delivered before kill returns to Python code
        raise AssertionError("SIGTERM did not interrupt the job")

    before = signal.getsignal(signal.SIGTERM)
    _patch_run(monkeypatch, job)
    assert cli.main(["train", "--out", str(tmp_path)]) == 143
    assert _stderr_lines(capsys) == ["srm train: terminated"]
    assert signal.getsignal(signal.SIGTERM) is before  # main puts the handler back


@pytest.fixture(params=["mujoco's file log", "dm_control's handler"])
def warning_handler(request):
    """MuJoCo's own handler (it logs to a file) or dm_control's (it routes warnings to absl
    logging and writes no file): importing dm_control anywhere installs it for the process."""
    import dm_control.mujoco  # noqa: F401  (installs its handler)

    installed = mujoco.get_mju_user_warning()
    if request.param == "mujoco's file log":
        mujoco.set_mju_user_warning(None)
    yield request.param
    mujoco.set_mju_user_warning(installed)


def test_diverged_twin_is_one_line_status_2_and_no_mujoco_log_in_cwd(
    tmp_path, monkeypatch, capsys, warning_handler
):
    from srm.twin.twin import Twin

    cwd = tmp_path / "cwd"
    cwd.mkdir()
    out = tmp_path / "out"
    monkeypatch.chdir(cwd)

    def job(args: argparse.Namespace) -> int:
        twin = Twin(seed=0)
        twin.step(0.5)
        twin.data.qvel[0] = float("nan")  # what a blown-up integration leaves behind
        twin.step(0.5)
        raise AssertionError("the twin did not diverge")

    before = mujoco.MjLogConfig.get().logfile
    _patch_run(monkeypatch, job)
    assert cli.main(["train", "--out", str(out)]) == 2
    lines = _stderr_lines(capsys)
    assert len(lines) == 1 and lines[0].startswith("srm train: error: twin diverged"), lines
    assert list(cwd.iterdir()) == []  # no MUJOCO_LOG.TXT in the working directory
    if warning_handler == "mujoco's file log":
        assert "QVEL" in (out / cli.MUJOCO_LOG).read_text().upper()
    assert mujoco.MjLogConfig.get().logfile == before  # the global config is put back


def test_no_out_dir_writes_no_mujoco_log_file(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    model = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><body><freejoint/><geom size='.1'/></body></worldbody></mujoco>"
    )
    data = mujoco.MjData(model)
    with cli.mujoco_log(None):
        data.qvel[0] = np.nan
        mujoco.mj_step(model, data)
        assert data.warning[mujoco.mjtWarning.mjWARN_BADQVEL].number == 1
    assert list(tmp_path.iterdir()) == []


def test_other_runtime_errors_still_raise(tmp_path, monkeypatch):
    def job(args: argparse.Namespace) -> int:
        raise RuntimeError("a bug, not a divergence")

    _patch_run(monkeypatch, job)
    with pytest.raises(RuntimeError, match="a bug"):
        cli.main(["train", "--out", str(tmp_path)])
    assert not (tmp_path / LOCK_NAME).exists()


HOLDER = textwrap.dedent(
    """
    import sys, time
    from srm.experiments.lock import output_lock

    with output_lock(sys.argv[1], "srm fake-job --out " + sys.argv[1]):
        print("held", flush=True)
        time.sleep(60)
    """
)


def test_second_writer_fails_at_once_naming_the_first_and_a_stale_lock_does_not_block(
    tmp_path, monkeypatch, capsys
):
    ran = []
    _patch_run(monkeypatch, lambda args: ran.append(args.out) or 0)
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLDER, str(tmp_path)], stdout=subprocess.PIPE, text=True
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        assert cli.main(["train", "--out", str(tmp_path)]) == 2
        lines = _stderr_lines(capsys)
        assert len(lines) == 1, lines
        assert lines[0].startswith(f"srm train: error: {tmp_path} is in use by pid {holder.pid} ")
        assert f"(srm fake-job --out {tmp_path})" in lines[0]
        assert ran == []  # the job never started
    finally:
        holder.kill()  # SIGKILL: the lock file stays, the kernel drops the flock
        holder.wait()
    assert (tmp_path / LOCK_NAME).read_text().split("\n")[0] == str(holder.pid)
    assert cli.main(["train", "--out", str(tmp_path)]) == 0
    assert ran == [str(tmp_path)]
    assert not (tmp_path / LOCK_NAME).exists()  # removed on release: no dotfile left in DIR


def test_lock_is_reentrant_within_a_process(tmp_path):
    with output_lock(tmp_path, "srm reproduce") as path:
        with output_lock(tmp_path / ".", "srm train"):  # the same DIR spelled differently
            assert path.exists()
        assert path.read_text() == f"{os.getpid()}\nsrm reproduce\n"
    assert not path.exists()
    with output_lock(tmp_path, "again"):  # and it can be taken again
        pass


def test_lock_message_names_owner(tmp_path):
    err = OutputDirLocked(tmp_path, "pid 12 (srm train --out x)")
    assert "in use by pid 12 (srm train --out x)" in str(err)


def test_python_dash_m_srm_is_the_srm_command(tmp_path):
    """``python -m srm`` from any directory: the namespace's one file, srm/__main__.py."""
    proc = subprocess.run(
        [sys.executable, "-m", "srm", "--help"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert "usage: srm" in proc.stdout and "reproduce" in proc.stdout
