"""Write the three example parts of the README's 3-D walkthrough as binary STL (metres).

    .venv/bin/python examples/meshes/make_meshes.py

- ``l_bracket.stl``: an L-bracket, the union of two boxes (a boolean: trimesh with manifold3d);
- ``hex_prism.stl``: a hexagonal prism (a six-sided cylinder);
- ``wedge.stl``: a right-triangular wedge (the convex hull of its six corners).

``tests/core/test_solid.py`` checks that the committed files are what this script
writes.
"""

from __future__ import annotations

import sys
from pathlib import Path

import trimesh

HERE = Path(__file__).resolve().parent


def l_bracket() -> trimesh.Trimesh:
    """A 40 x 15 mm base, 12 mm thick, with a 12 mm upright at one end: 30 mm high in all."""
    base = trimesh.creation.box((0.040, 0.015, 0.012))
    upright = trimesh.creation.box((0.012, 0.015, 0.024))
    upright.apply_translation((0.014, 0.0, 0.012))
    return base.union(upright)


def hex_prism() -> trimesh.Trimesh:
    """Corners 18 mm from the axis, 30 mm long."""
    return trimesh.creation.cylinder(radius=0.018, height=0.030, sections=6)


def wedge() -> trimesh.Trimesh:
    """Legs of 40 and 25 mm, 15 mm thick."""
    corners = [(x, y, z) for z in (0.0, 0.015) for x, y in ((0, 0), (0.040, 0), (0, 0.025))]
    return trimesh.convex.convex_hull(corners)


PARTS = {"l_bracket": l_bracket, "hex_prism": hex_prism, "wedge": wedge}


def main(out: Path = HERE) -> None:
    for name, make in PARTS.items():
        mesh = make()
        assert mesh.is_watertight, name
        path = out / f"{name}.stl"
        path.write_bytes(mesh.export(file_type="stl"))
        print(f"{path}: {len(mesh.faces)} triangles, {mesh.volume * 1e6:.2f} cm^3")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else HERE)
