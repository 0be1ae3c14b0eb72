"""No orphans: the training workers (and multiprocessing's resource tracker) die with `srm`.

A real `srm train` process whose job is the training pool's code path (``run_in_workers``, the
same spawn pool, initializer and shutdown as the estimators use) with a long task in place of
training, so the workers are alive when the parent is killed.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from srm.experiments.lock import LOCK_NAME

pytestmark = [
    pytest.mark.slow,  # spawning two workers (torch imports) takes seconds on 2 cores
    pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc"),
]

PARENT = textwrap.dedent(
    """
    import sys
    import time
    from pathlib import Path


    def task(marker):
        Path(marker).touch()  # the worker is past its initializer and busy
        time.sleep(120)
        return marker


    if __name__ == "__main__":
        from srm.experiments import cli, train

        out = sys.argv[1]

        def run(args):
            train.run_in_workers(task, [f"{out}/w0", f"{out}/w1"])
            return 0

        train.run = run
        sys.exit(cli.main(["train", "--out", out]))
    """
)
GRACE_S = 5.0  # every child must be gone this long after the parent is signalled


def _children(pid: int) -> list[int]:
    kids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            # pid (comm) state ppid ...; comm may hold spaces, so split after its ')'
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                kids.append(int(entry.name))
    return kids


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"  # a zombie has exited; only its reaping is left


@pytest.mark.parametrize("how", ["SIGKILL", "SIGTERM", "SIGINT"])
def test_workers_and_tracker_die_with_the_parent(how, tmp_path):
    script = tmp_path / "parent.py"
    script.write_text(PARENT)
    out = tmp_path / "out"
    parent = subprocess.Popen(
        [sys.executable, str(script), str(out)],
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group: SIGINT to it is a terminal's Ctrl-C
    )
    try:
        deadline = time.monotonic() + 120.0
        while not ((out / "w0").exists() and (out / "w1").exists()):
            assert parent.poll() is None, parent.stderr.read()
            assert time.monotonic() < deadline, "the workers did not start"
            time.sleep(0.1)
        kids = _children(parent.pid)
        assert len(kids) == 3, kids  # two workers and the resource tracker
        if how == "SIGINT":
            os.killpg(parent.pid, signal.SIGINT)
        else:
            parent.send_signal(getattr(signal, how))
        t0 = time.monotonic()
        while any(_alive(k) for k in kids) and time.monotonic() - t0 < GRACE_S:
            time.sleep(0.02)
        left = [k for k in kids if _alive(k)]
        assert left == [], f"orphans {left} after {GRACE_S} s"
        rc = parent.wait(timeout=GRACE_S)
    finally:
        for k in _children(parent.pid):
            os.kill(k, signal.SIGKILL)
        if parent.poll() is None:
            parent.kill()
            parent.wait()
    err = parent.stderr.read()
    if how == "SIGKILL":
        assert rc == -signal.SIGKILL
        return
    word, status = {"SIGTERM": ("terminated", 143), "SIGINT": ("interrupted", 130)}[how]
    assert (rc, err) == (status, f"srm train: {word}\n")
    assert not (out / LOCK_NAME).exists()
