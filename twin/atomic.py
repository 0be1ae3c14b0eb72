"""Atomic writes and checked reads: a result file is either complete or absent, never half
written, and what a later stage reads back is what was written (a content digest) with every
field checked (``FileCheck``).

The bottom of the import graph: it imports nothing of the project, and every room may use it.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any


def atomic_write(path: Path, write: Callable[[Path], object]) -> Path:
    """Call ``write(tmp)`` on a temporary file beside ``path``, then rename it into place."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    try:
        write(Path(tmp))
        # mkstemp makes 0600 files; results get the permissions an ordinary write would give.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def atomic_write_text(path: Path, text: str) -> Path:
    return atomic_write(path, lambda tmp: tmp.write_text(text))


def atomic_write_json(path: Path, data: Any) -> Path:
    return atomic_write_text(path, json.dumps(data, indent=2, sort_keys=False) + "\n")


DIGEST_FIELD = "content_sha256"  # in a JSON file: sha256 of the canonical JSON of all else
_HEX = frozenset("0123456789abcdef")


def canonical_json(data: Any) -> str:
    """One spelling of ``data``: sorted keys, no spaces, floats as ``repr`` (exact round trip)."""
    return json.dumps(data, sort_keys=True, separators=(",", ":"), ensure_ascii=True)


def content_digest(data: Any) -> str:
    """sha256 (hex) of ``canonical_json(data)``."""
    return hashlib.sha256(canonical_json(data).encode()).hexdigest()


def is_sha256(value: Any) -> bool:
    return isinstance(value, str) and len(value) == 64 and set(value) <= _HEX


def seal_json(data: dict[str, Any]) -> dict[str, Any]:
    """``data`` with ``DIGEST_FIELD`` added last, over what the JSON file will read back as."""
    # Digest what a reader parses (tuples become lists, numpy floats plain floats), not the
    # writer's objects, so that the check on load compares like with like.
    plain = json.loads(json.dumps(data))
    plain.pop(DIGEST_FIELD, None)
    return {**plain, DIGEST_FIELD: content_digest(plain)}


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


class FileCheck:
    """The field checks of one file: each failure is one ValueError naming the file, the field,
    the value and what is allowed, and how to make a good file (``remedy``)."""

    def __init__(self, path: str | Path, remedy: str) -> None:
        self.path = Path(path)
        self.remedy = remedy

    def error(self, field: str, value: Any, allowed: str) -> ValueError:
        return ValueError(
            f"{self.path}: field {field!r} is {_short(value)}, expected {allowed}; {self.remedy}"
        )

    def missing(self, field: str) -> ValueError:
        return ValueError(f"{self.path}: field {field!r} is missing; {self.remedy}")

    def read_sealed(self) -> dict[str, Any]:
        """The JSON file at ``path`` without its digest, refused unless it parses and the digest
        matches (``FileNotFoundError`` when it is absent)."""
        try:
            data = json.loads(self.path.read_text())
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ValueError(f"{self.path}: not JSON ({exc}); {self.remedy}") from None
        return self.verify_digest(data)

    def verify_digest(self, data: Any) -> dict[str, Any]:
        """``data`` (a parsed JSON file) without its digest, refused unless the digest matches."""
        if not isinstance(data, dict):
            raise self.error("(top level)", type(data).__name__, "a JSON object")
        if DIGEST_FIELD not in data:
            raise ValueError(
                f"{self.path}: no {DIGEST_FIELD} (its content digest): written by an older "
                f"version, or edited; {self.remedy}"
            )
        stored = data[DIGEST_FIELD]
        if not is_sha256(stored):
            raise self.error(DIGEST_FIELD, stored, "64 lower-case hex digits")
        body = {k: v for k, v in data.items() if k != DIGEST_FIELD}
        actual = content_digest(body)
        if actual != stored:
            raise ValueError(
                f"{self.path}: content does not match its {DIGEST_FIELD} (stored "
                f"{stored[:12]}..., content {actual[:12]}...): the file was changed or "
                f"corrupted after it was written; {self.remedy}"
            )
        return body

    def get(self, data: dict[str, Any], key: str, field: str | None = None) -> Any:
        field = field or key
        if key not in data:
            raise self.missing(field)
        return data[key]

    def mapping(self, value: Any, field: str, keys: tuple[str, ...] = ()) -> dict[str, Any]:
        """``value`` as a dict with string keys, holding at least ``keys``."""
        if not isinstance(value, dict) or not all(isinstance(k, str) for k in value):
            raise self.error(field, value, "an object (a mapping of names)")
        for key in keys:
            if key not in value:
                raise self.missing(f"{field}.{key}")
        return value

    def string(self, value: Any, field: str, choices: tuple[str, ...] | None = None) -> str:
        if not isinstance(value, str):
            raise self.error(field, value, "a string")
        if choices is not None and value not in choices:
            raise self.error(field, value, f"one of {choices}")
        return value

    def number(
        self,
        value: Any,
        field: str,
        *,
        lo: float | None = None,
        hi: float | None = None,
        lo_open: bool = False,
        finite: bool = True,
    ) -> float:
        """A finite int or float (not a bool) in [lo, hi] (``lo_open``: (lo, hi]); with
        ``finite=False`` and no bounds, any int or float (a later check judges its value)."""
        left = "(" if lo_open else "["
        allowed = f"a finite number in {left}{'-inf' if lo is None else lo}, "
        allowed += f"{'inf' if hi is None else hi}]"
        if not finite:
            allowed = "a number"
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        ok = ok and (not finite or math.isfinite(value))
        ok = ok and (lo is None or (value > lo if lo_open else value >= lo))
        ok = ok and (hi is None or value <= hi)
        if not ok:
            raise self.error(field, value, allowed)
        return value

    def integer(self, value: Any, field: str, *, lo: int | None = None) -> int:
        if not isinstance(value, int) or isinstance(value, bool) or (lo is not None and value < lo):
            raise self.error(field, value, "an integer" + ("" if lo is None else f" >= {lo}"))
        return value

    def sequence(self, value: Any, field: str, *, length: int | None = None) -> list[Any]:
        if not isinstance(value, (list, tuple)) or (length is not None and len(value) != length):
            raise self.error(
                field, value, "a list" + ("" if length is None else f" of {length} entries")
            )
        return list(value)

    def numbers(
        self, value: Any, field: str, *, length: int | None = None, **bounds: Any
    ) -> list[float]:
        items = self.sequence(value, field, length=length)
        return [self.number(v, f"{field}[{i}]", **bounds) for i, v in enumerate(items)]

    def integers(self, value: Any, field: str, *, length: int | None = None) -> list[int]:
        items = self.sequence(value, field, length=length)
        return [self.integer(v, f"{field}[{i}]") for i, v in enumerate(items)]

    def strings(self, value: Any, field: str, choices: tuple[str, ...] | None = None) -> list[str]:
        items = self.sequence(value, field)
        return [self.string(v, f"{field}[{i}]", choices) for i, v in enumerate(items)]
