"""Open a recording in the Rerun viewer, or say how to.

The viewer is the ``rerun`` executable that the rerun-sdk package installs. It is
looked up on ``PATH`` and next to the running interpreter (a virtualenv's ``bin``
folder is often not on ``PATH``). It is a native window, so on Linux it needs a
display; without one this module only explains what to run instead.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

from ..errors import OutputPathError

VIEWER_EXECUTABLE = "rerun"
#: The first bytes of every .rrd file rerun-sdk 0.41 writes.
RRD_MAGIC = b"RRF2"
#: Returned when the viewer cannot be started here; the printed line says what to do.
EXIT_NO_VIEWER = 1


def find_viewer() -> str | None:
    """The path of the ``rerun`` viewer executable, or None if it is not installed."""
    search = os.pathsep.join([os.environ.get("PATH", ""), str(Path(sys.executable).parent)])
    return shutil.which(VIEWER_EXECUTABLE, path=search)


def has_display() -> bool:
    """Whether a native window can open: always off Linux, else when X11 or Wayland is reachable."""
    if not sys.platform.startswith("linux"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def view(path: Path) -> int:
    """Open ``path`` in the Rerun viewer and wait until it is closed.

    If the viewer is not installed, or there is no display to show it on, print one
    line to stderr saying how to view the file instead.

    Args:
        path: A ``.rrd`` file.

    Returns:
        The viewer's exit code, or :data:`EXIT_NO_VIEWER` if it could not be started.

    Raises:
        OutputPathError: If ``path`` does not exist, is not a file, or is not a recording.
    """
    path = Path(path)
    if not path.exists():
        raise OutputPathError(f"recording {path} does not exist")
    if not path.is_file():
        raise OutputPathError(f"{path} is not a file; give the path of a .rrd recording")
    with open(path, "rb") as f:
        if f.read(len(RRD_MAGIC)) != RRD_MAGIC:
            raise OutputPathError(f"{path} is not a Rerun recording (.rrd)")
    exe = find_viewer()
    if exe is None:
        sys.stderr.write(
            f"crux-mj: the Rerun viewer is not installed; install it with `pip install rerun-sdk` "
            f"and run `rerun {path}`\n"
        )
        return EXIT_NO_VIEWER
    if not has_display():
        sys.stderr.write(
            f"crux-mj: no display to open the Rerun viewer on; run `rerun {path}` on a machine with one, "
            f"or `{exe} --serve-web {path}` here and open the address it prints\n"
        )
        return EXIT_NO_VIEWER
    return subprocess.call([exe, str(path)])
