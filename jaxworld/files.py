"""Files that are never seen half-written: a temporary file in the same folder, then one rename."""

from __future__ import annotations

import json
import os
import tempfile


def write_text_atomic(path: str, text: str) -> None:
    """Write `text` to `path` so that a reader sees the old file or the new one, never a torn one."""
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=folder, prefix="." + os.path.basename(path) + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.chmod(tmp, 0o666 & ~_UMASK)  # as open() would make it (mkstemp makes files private)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _read_umask() -> int:
    mask = os.umask(0)  # (read once, at import: setting it briefly is not safe beside other threads)
    os.umask(mask)
    return mask


_UMASK = _read_umask()


def write_json_atomic(path: str, payload, indent: int | None = 1) -> None:
    write_text_atomic(path, json.dumps(payload, indent=indent))


def check_writable(path: str) -> None:
    """Fail now, naming the path, if a file cannot be written there later (its folder is made if missing)."""
    folder = os.path.dirname(os.path.abspath(path))
    try:
        os.makedirs(folder, exist_ok=True)
    except OSError as e:
        raise ValueError(f"{path}: cannot create its folder ({e.strerror})") from None
    if os.path.isdir(path):
        raise ValueError(f"{path}: is a folder, not a file")
    if not os.access(folder, os.W_OK):
        raise ValueError(f"{path}: its folder is not writable")
