"""Writing Rerun ``.rrd`` files offline: one file's life cycle, and the helpers every recording uses.

Each file has its own ``RecordingStream`` with a fresh random recording id, so any
number of recordings can be written at once (one per thread) and opened side by side
without mixing. A recording is written to a hidden temporary file next to the target
and moved into place when its :class:`Recorder` closes, on success, on an error and on
Ctrl-C alike: the file at the target path is always a finalised, readable ``.rrd``
(with Rerun's footer). If logging stopped early, the file holds what was logged and the
recording property ``status`` says why. Only a hard kill (SIGKILL, power loss) skips
this; it leaves the ``.part`` file and never a half-written target.

The layout (a Rerun blueprint) is stored in the file, so ``rerun FILE.rrd`` opens it
with no setup. Each layout has its own application id: the viewer keeps one layout per
application, and a file opened after another of another layout must not inherit it.
"""

from __future__ import annotations

import os
import uuid
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from ..errors import OutputPathError
from .files import check_output_file

#: Value of the ``status`` recording property of a recording that was finished;
#: an interrupted one says ``incomplete: <reason>``.
STATUS_COMPLETE = "complete"
STATUS_PROPERTY = "status"


class Recorder:
    """The life cycle of one ``.rrd`` file: open, log through :attr:`stream`, finalise.

    Use as a context manager. Leaving the block for any reason (including an
    exception or ``KeyboardInterrupt``, which are not swallowed) finalises the file
    and moves it to ``path``; the ``status`` property then records the reason.

    Args:
        path: Target file.
        name: Recording name shown in the viewer.
        blueprint: The layout to store in the file (it is made active on open).
        application_id: Rerun application id: one per layout.

    Raises:
        OutputPathError: If the path cannot be written.
    """

    def __init__(self, path: Path, name: str, blueprint: rrb.Blueprint, application_id: str) -> None:
        self.path = check_output_file(Path(path), ".rrd")
        self._tmp = self.path.with_name(f".{self.path.name}.{uuid.uuid4().hex[:8]}.part")
        self._closed = False
        #: The stream to log to; always pass it explicitly, never the global one.
        self.stream = rr.RecordingStream(application_id, recording_id=uuid.uuid4())
        try:
            self.stream.save(self._tmp)
        except Exception as exc:
            raise OutputPathError(f"cannot write {self.path}: {exc}") from exc
        try:
            self.stream.send_blueprint(blueprint, make_active=True, make_default=True)
            self.stream.send_recording_name(name)
        except BaseException:
            self.close(status="incomplete: failed while opening")
            raise

    @property
    def closed(self) -> bool:
        """Whether the file has been finalised."""
        return self._closed

    def close(self, status: str = STATUS_COMPLETE) -> None:
        """Record ``status``, finalise the file and move it into place. Safe to call twice.

        Raises:
            OutputPathError: If the finished file could not be moved to the target path.
        """
        if self._closed:
            return
        self._closed = True
        # Each step runs even if the one before raised (say a second Ctrl-C): disconnect()
        # flushes every pending chunk and writes the footer, then the file moves into place.
        try:
            self.stream.send_property(STATUS_PROPERTY, rr.AnyValues(status=status))
        finally:
            try:
                self.stream.disconnect()
            finally:
                self._move_into_place()

    def _move_into_place(self) -> None:
        try:
            os.replace(self._tmp, self.path)
        except OSError as exc:
            self._tmp.unlink(missing_ok=True)
            raise OutputPathError(f"cannot write {self.path}: {exc}") from exc

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: object) -> None:
        if exc_type is None:
            self.close()
        else:
            reason = exc_type.__name__ + (f": {exc}" if str(exc) else "")
            self.close(status=f"incomplete: {reason}")


def rgba32(colors) -> np.ndarray:
    """Colours (r, g, b[, a]) in 0..255, one or (n, 3|4), packed as 0xRRGGBBAA: Rerun's fast path."""
    c = np.atleast_2d(np.asarray(colors, dtype=np.uint32))
    if c.shape[1] == 3:
        c = np.concatenate([c, np.full((len(c), 1), 255, dtype=np.uint32)], axis=1)
    return (c[:, 0] << 24) | (c[:, 1] << 16) | (c[:, 2] << 8) | c[:, 3]


def with_z(xy: np.ndarray, z_m: float) -> np.ndarray:
    return np.concatenate([xy, np.full(xy.shape[:-1] + (1,), z_m)], axis=-1)
