"""Provenance of results: code version, git commit, host, time, input file hashes."""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import math
import platform
import subprocess
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rom._version import __version__

REPO_ROOT = Path(__file__).resolve().parents[1]


def git_commit() -> str:
    """Commit of the working tree the code runs from ("unknown" outside a git checkout)."""
    try:
        out = subprocess.run(
            ["git", "-C", str(REPO_ROOT), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        )
        dirty = subprocess.run(
            ["git", "-C", str(REPO_ROOT), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        )
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return out.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")


def file_sha256(path: str | Path) -> str:
    """SHA-256 hex digest of a file's bytes."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def provenance(**inputs: object) -> dict[str, object]:
    """Standard provenance block; keyword arguments describe the inputs."""
    return {
        "code_version": __version__,
        "git_commit": git_commit(),
        "created_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "host": platform.node(),
        "python": platform.python_version(),
        "inputs": inputs,
    }


def json_safe(value: object) -> object:
    """``value`` with every non-finite float (NaN, infinity) replaced by None (JSON null).

    Mappings, lists, tuples and numpy arrays and scalars are walked; a missing number is
    null in JSON, never the non-standard ``NaN``/``Infinity`` tokens.
    """
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    tolist = getattr(value, "tolist", None)
    if callable(tolist) and type(value).__module__ == "numpy":
        return json_safe(tolist())
    return value


def write_json(
    path: str | Path, payload: object, *, default: Callable[[Any], Any] | None = None
) -> Path:
    """Write ``payload`` as indented JSON, creating parent folders.

    Non-finite numbers are written as null (:func:`json_safe`), never as JSON numbers;
    ``default`` converts objects that JSON does not know (as in :func:`json.dumps`).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(json_safe(payload), indent=2, allow_nan=False, default=default)
    path.write_text(text + "\n", encoding="utf-8")
    return path
