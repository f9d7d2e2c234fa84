"""Object meshes: static STL files in ``assets/meshes``, loaded with trimesh.

Label i gets shape ``SHAPE_ORDER[i % 8]`` and a colour of its own from an evenly
spaced hue wheel, so the first eight labels differ in both shape and colour and all
26 differ in colour.
"""

from __future__ import annotations

import colorsys
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
import trimesh

SHAPE_ORDER = ("box", "sphere", "cylinder", "cone", "capsule", "torus", "octahedron", "ring")
#: The agent's colour, in the scene and in recordings: a dark grey no object's hue comes near.
AGENT_RGBA = (0.15, 0.15, 0.15, 1.0)


def assets_dir() -> Path:
    """The ``assets`` folder: inside the installed package (wheel) or at the repository root (editable)."""
    package = Path(__file__).resolve().parents[1]
    for candidate in (package / "assets", package.parent / "assets"):
        if (candidate / "meshes").is_dir():
            return candidate
    raise FileNotFoundError(f"crux-mj assets not found next to {package}; reinstall the package")


@dataclass(frozen=True)
class ObjectMesh:
    """A unit-sized mesh (fits a unit cube, base at z = -0.5) with its colour."""

    shape: str
    vertices: np.ndarray
    faces: np.ndarray
    rgba: tuple[float, float, float, float]


def label_rgba(index: int, n_labels: int) -> tuple[float, float, float, float]:
    """A distinct, saturated colour for label ``index`` of ``n_labels``."""
    r, g, b = colorsys.hsv_to_rgb((index / max(n_labels, 1)) % 1.0, 0.75, 0.9)
    return (r, g, b, 1.0)


@lru_cache(maxsize=len(SHAPE_ORDER))
def _load(shape: str) -> tuple[np.ndarray, np.ndarray]:
    mesh = trimesh.load_mesh(assets_dir() / "meshes" / f"{shape}.stl")
    return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int32)


def object_mesh(index: int, n_labels: int) -> ObjectMesh:
    """The mesh and colour of label ``index``."""
    shape = SHAPE_ORDER[index % len(SHAPE_ORDER)]
    vertices, faces = _load(shape)
    return ObjectMesh(shape, vertices.copy(), faces.copy(), label_rgba(index, n_labels))
