"""One writer per output directory: an advisory ``flock`` on ``DIR/.srm.lock``.

The lock file holds the owner's pid and command line, so a second run into the same DIR can say
which process has it. ``flock`` belongs to the open file, so the kernel drops it when the owner
exits, however it exits (SIGKILL included): a lock file left behind by a dead process blocks
nothing. The owner unlinks the file while it still holds the lock, so a finished run leaves no
dotfile in DIR. The lock is re-entrant within a process (``srm reproduce`` runs identify, train
and track in-process, each of which may take it), counted per directory.
"""

from __future__ import annotations

import fcntl
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

LOCK_NAME = ".srm.lock"

# resolved DIR -> (open lock file descriptor, depth) for the locks this process holds
_held: dict[Path, tuple[int, int]] = {}


class OutputDirLocked(RuntimeError):
    """Another process is writing into the output directory."""

    def __init__(self, out_dir: Path, owner: str) -> None:
        super().__init__(
            f"{out_dir} is in use by {owner}; wait for it to finish or stop it "
            "(one run per output directory)"
        )
        self.out_dir = out_dir
        self.owner = owner


def _owner(fd: int) -> str:
    """Who holds the lock, from the file's contents (pid line, then command line)."""
    try:
        text = os.pread(fd, 4096, 0).decode("utf-8", "replace")
    except OSError:
        text = ""
    pid, _, command = text.partition("\n")
    if not pid.strip():
        # The owner has the lock but has not written its line yet (or it is from an older srm).
        return "another process"
    command = command.strip()
    return f"pid {pid.strip()}" + (f" ({command})" if command else "")


def _acquire(path: Path, command: str) -> int:
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            owner = _owner(fd)
            os.close(fd)
            raise OutputDirLocked(path.parent, owner) from None
        except BaseException:
            os.close(fd)
            raise
        # The previous owner may have unlinked the file between our open and our flock: then we
        # hold a lock on an orphaned inode that a third run would not see. Retry on the new file.
        try:
            same = os.path.samestat(os.fstat(fd), os.stat(path))
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{os.getpid()}\n{command}\n".encode(), 0)
    return fd


@contextmanager
def output_lock(out_dir: str | Path, command: str) -> Iterator[Path]:
    """Hold DIR's lock for the block (creating DIR if missing); yields the lock file's path.

    Raises ``OutputDirLocked`` at once, naming the owner's pid and command, when another process
    holds it; never waits.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    key = out.resolve()
    path = key / LOCK_NAME
    if key in _held:
        fd, depth = _held[key]
        _held[key] = (fd, depth + 1)
    else:
        fd = _acquire(path, command)
        _held[key] = (fd, 1)
    try:
        yield path
    finally:
        fd, depth = _held[key]
        if depth > 1:
            _held[key] = (fd, depth - 1)
        else:
            del _held[key]
            # Unlink while still holding the lock, so no one can lock this inode after us and
            # believe it owns DIR (see the samestat check in _acquire).
            try:
                os.unlink(path)
            except FileNotFoundError:
                pass
            os.close(fd)
