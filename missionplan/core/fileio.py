"""Atomic file output: write to a temporary file beside the target, then rename.

An interrupted run therefore leaves either the old file or the new one, never
half of one.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

from missionplan.core.errors import InputError


def read_json(path: str | Path, error: type[InputError] | None = None, missing: str = "file not found") -> Any:
    """Parse a JSON file; a missing, non-UTF-8 or malformed file raises ``error(path, None, message)``
    (an :class:`missionplan.core.errors.InputError` subclass, so the message names the file)."""
    error = error or InputError
    path = Path(path)
    if not path.is_file():
        raise error(path, None, missing)
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise error(path, None, "not UTF-8 text") from None
    except json.JSONDecodeError as exc:
        raise error(path, None, f"not valid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}") from None


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (temp file in the same folder + os.replace)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return path


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write UTF-8 ``text`` to ``path`` atomically."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | Path, obj: Any, indent: int | None = 2) -> Path:
    """Write ``obj`` as JSON to ``path`` atomically (NaN refused: JSON has none)."""
    return atomic_write_text(path, json.dumps(obj, indent=indent, allow_nan=False) + "\n")


def atomic_savefig(fig: Any, path: str | Path, **kwargs: Any) -> Path:
    """Save a matplotlib figure atomically (PNG unless ``format`` says otherwise)."""
    import io

    buf = io.BytesIO()
    kwargs.setdefault("format", Path(path).suffix.lstrip(".") or "png")
    fig.savefig(buf, **kwargs)
    return atomic_write_bytes(path, buf.getvalue())
