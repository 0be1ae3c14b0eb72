"""What a job tells its user while it runs and when it ends: stage headers with elapsed times, and
the closing summary (the files it wrote, one line per headline number).

Headers, elapsed times and the summary go to stdout, flushed, so a log of stdout reads as the
run's story; live progress bars (tqdm) go to stderr, as tqdm does, and errors to stderr as one
line (``srm.experiments.cli.main``). Nothing here touches a computation.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

from srm.experiments.lock import LOCK_NAME


def _elapsed(seconds: float) -> str:
    if seconds < 60:
        return f"{seconds:.1f} s"
    minutes, secs = divmod(round(seconds), 60)
    return f"{minutes} min {secs:02d} s"


def header(title: str) -> None:
    """``== title ==`` on stdout."""
    print(f"== {title} ==", flush=True)


@contextmanager
def stage(title: str) -> Iterator[None]:
    """A stage: its header first, and ``   done in T`` once it completes (nothing on an error)."""
    header(title)
    t0 = time.perf_counter()
    yield
    print(f"   done in {_elapsed(time.perf_counter() - t0)}", flush=True)


def snapshot(out_dir: str | Path) -> dict[Path, tuple[int, int]]:
    """Every file under ``out_dir`` but the lock -> (mtime_ns, size), for ``written``."""
    out_dir = Path(out_dir)
    found: dict[Path, tuple[int, int]] = {}
    if not out_dir.is_dir():
        return found
    for root, dirs, names in os.walk(out_dir):
        dirs[:] = sorted(d for d in dirs if not d.startswith("."))
        for name in sorted(names):
            if name == LOCK_NAME or name.startswith("."):
                continue
            path = Path(root) / name
            try:
                st = path.stat()
            except FileNotFoundError:
                continue
            found[path] = (st.st_mtime_ns, st.st_size)
    return found


def written(
    out_dir: str | Path, before: dict[Path, tuple[int, int]]
) -> tuple[list[Path], list[Path]]:
    """(files written since ``before`` was taken, files there already and left as they were)."""
    now = snapshot(out_dir)
    new = [p for p, stamp in now.items() if before.get(p) != stamp]
    kept = [p for p, stamp in now.items() if before.get(p) == stamp]
    return new, kept


GROUP_LIMIT = 12  # more files than this under one folder of DIR are listed as a count


def grouped(paths: Iterable[Path], out_dir: Path, *, relative: bool = False) -> list[str]:
    """One line per path, but one "FOLDER/ (N files)" line for a folder of DIR that holds more
    than GROUP_LIMIT of them (a sweep's tasks/ holds thousands)."""

    def parts(p: Path) -> tuple[str, ...]:
        try:
            return p.relative_to(out_dir).parts
        except ValueError:
            return ()

    rows = [(p, parts(p)) for p in paths]
    top: dict[str, int] = {}
    for _, ps in rows:
        if len(ps) > 1:
            top[ps[0]] = top.get(ps[0], 0) + 1
    out, shown = [], set()
    for p, ps in rows:
        if len(ps) > 1 and top[ps[0]] > GROUP_LIMIT:
            if ps[0] not in shown:
                shown.add(ps[0])
                folder = Path(ps[0]) if relative else out_dir / ps[0]
                out.append(f"{folder}/ ({top[ps[0]]} files)")
            continue
        out.append(str(p.relative_to(out_dir)) if relative and ps else str(p))
    return out


def summary(
    job: str,
    out_dir: str | Path,
    before: dict[Path, tuple[int, int]],
    *,
    elapsed: float,
    headlines: Iterable[str] = (),
    extra_files: Iterable[Path] = (),
) -> None:
    """The closing lines of a job: how long it took, every file it wrote (paths), the files it
    reused, and one line per headline number."""
    out_dir = Path(out_dir)
    new, kept = written(out_dir, before)
    new += [Path(p) for p in extra_files if Path(p) not in new]
    print(f"== srm {job}: done in {_elapsed(elapsed)} ==", flush=True)
    print(f"wrote {len(new)} file(s):")
    for line in grouped(new, out_dir):
        print(f"  {line}")
    if kept:
        rel = ", ".join(grouped(kept, out_dir, relative=True))
        print(f"kept from an earlier run in {out_dir}: {rel}")
    lines = list(headlines)
    if lines:
        print("headlines:")
        for line in lines:
            print(f"  {line}")
    print(end="", flush=True)
