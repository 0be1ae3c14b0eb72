"""``--cluster tcp://``: a sweep joins a scheduler and workers started by hand with the `dask`
command (as the README documents), loses its only worker to SIGKILL mid-sweep, goes on when
another joins, and gives the in-process results bit for bit."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from srm.experiments import sweep

DASK = str(Path(sys.executable).with_name("dask"))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _start(*args: str) -> subprocess.Popen:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.Popen(
        [DASK, *args],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=env,
        start_new_session=True,
    )


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)


@pytest.mark.slow
def test_a_sweep_on_a_running_scheduler_survives_a_lost_worker(tmp_path):
    if not Path(DASK).exists():
        pytest.skip(f"no dask command beside {sys.executable}")
    address = f"tcp://127.0.0.1:{_free_port()}"
    procs = [_start("scheduler", "--host", "127.0.0.1", "--port", address.rsplit(":", 1)[1])]
    worker_args = ("worker", address, "--nthreads", "1", "--no-nanny", "--no-dashboard")
    try:
        procs.append(_start(*worker_args))
        deadline = time.monotonic() + 60
        while True:  # the scheduler takes a moment to listen
            try:
                client = sweep.open_client(address)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.5)
        client.wait_for_workers(1, timeout=60)
        graph = sweep.simulate_graph(4, 10.0)
        out = tmp_path / "cluster"
        result: dict = {}
        run = threading.Thread(target=lambda: result.update(r=sweep.execute(graph, out, client)))
        run.start()
        tasks = out / sweep.TASKS_DIR
        deadline = time.monotonic() + 120
        while not any(tasks.glob(f"*/{sweep.RESULT}")):  # one task done: the worker is busy
            assert time.monotonic() < deadline and run.is_alive()
            time.sleep(0.05)
        _stop(procs[1])  # the only worker dies mid-task: nothing runs until another joins
        procs.append(_start(*worker_args))
        run.join(timeout=180)
        assert not run.is_alive()
        report = result["r"]
        assert sorted(report.computed) == sorted(graph.tasks) and not report.failed
        client.close()
    finally:
        for p in procs:
            _stop(p)
    inline = tmp_path / "inline"
    sweep.execute_inline(graph, inline)
    for key in graph.tasks:
        a = json.loads((out / sweep.TASKS_DIR / key / sweep.RESULT).read_text())
        b = json.loads((inline / sweep.TASKS_DIR / key / sweep.RESULT).read_text())
        assert a["metrics"] == b["metrics"]  # bit for bit, whichever worker ran it
