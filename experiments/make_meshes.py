"""Regenerate the static object meshes in ``assets/meshes`` with trimesh.

Each shape fits in a unit cube centred on the origin, resting on z = -0.5; the arena
scales it to the cell. Run from the repository root:

    python experiments/make_meshes.py
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh
import trimesh.creation as creation

SHAPES = {
    "box": lambda: creation.box(extents=(1.0, 1.0, 1.0)),
    "sphere": lambda: creation.icosphere(subdivisions=2, radius=0.5),
    "cylinder": lambda: creation.cylinder(radius=0.5, height=1.0, sections=24),
    "cone": lambda: creation.cone(radius=0.5, height=1.0, sections=24),
    "capsule": lambda: creation.capsule(height=0.5, radius=0.25, count=[12, 12]),
    "torus": lambda: creation.torus(major_radius=0.35, minor_radius=0.15, major_sections=24, minor_sections=12),
    "octahedron": lambda: trimesh.Trimesh(
        vertices=np.array([[0.5, 0, 0], [-0.5, 0, 0], [0, 0.5, 0], [0, -0.5, 0], [0, 0, 0.5], [0, 0, -0.5]]),
        faces=np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]]),
    ),
    "ring": lambda: creation.annulus(r_min=0.25, r_max=0.5, height=0.5, sections=24),
}


def normalise(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Centre on the origin in x, y; put the base at z = -0.5; fit in a unit cube."""
    mesh = mesh.copy()
    lo, hi = mesh.bounds
    mesh.apply_translation(-(lo + hi) / 2.0)
    mesh.apply_scale(1.0 / float(np.max(hi - lo)))
    lo, hi = mesh.bounds
    mesh.apply_translation([0.0, 0.0, -0.5 - lo[2]])
    return mesh


def main() -> None:
    out = Path(__file__).resolve().parents[1] / "assets" / "meshes"
    out.mkdir(parents=True, exist_ok=True)
    for name, make in SHAPES.items():
        normalise(make()).export(out / f"{name}.stl")
        print(out / f"{name}.stl")


if __name__ == "__main__":
    main()
