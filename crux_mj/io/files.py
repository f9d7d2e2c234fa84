"""Writing results files: atomically, and in one stable JSON format."""

from __future__ import annotations

import json
import os
import uuid
from pathlib import Path

from ..errors import OutputPathError


def write_atomic(path: Path, data: bytes | str) -> None:
    """Write a file through a temporary neighbour and ``os.replace``, so readers never see half a file."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "wb") as f:
        f.write(data.encode() if isinstance(data, str) else data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def dumps(obj) -> str:
    """The one JSON formatting used for every results file (stable across runs)."""
    return json.dumps(obj, indent=2) + "\n"


def check_output_file(path: Path | str, suffix: str, overwrite: bool = True) -> Path:
    """Check, before any work is done, that a results file can be written at ``path``.

    The folder must exist and take a new file of this name: a probe file beside it is
    created and removed, so a name too long for the file system, a read-only or virtual
    folder (``/proc``) is refused now, not after the run.

    Raises:
        OutputPathError: If the name is empty or lacks ``suffix``, the path is a folder, the
            folder is missing or unwritable, or the file exists and ``overwrite`` is false.
    """
    if not str(path).strip():
        raise OutputPathError(f"the output path is empty; give a file name ending in {suffix}")
    path = Path(path)
    if path.suffix != suffix:
        raise OutputPathError(f"{path} does not end in {suffix}; give a file name ending in {suffix}")
    parent = path.parent if str(path.parent) else Path(".")
    try:
        if path.is_dir():
            raise OutputPathError(f"{path} is a folder; give a file name ending in {suffix}")
        if not parent.is_dir():
            raise OutputPathError(f"cannot write {path}: folder {parent} does not exist")
        if path.exists() and not overwrite:
            raise OutputPathError(f"{path} exists; remove it or choose another path")
        probe = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.probe")
        probe.touch(exist_ok=False)
        probe.unlink()
    except OSError as exc:
        raise OutputPathError(f"cannot write {path}: {exc.strerror or exc}") from None
    return path
