"""Regenerate the small STL meshes of the simulation tests (run once, by hand).

hopper.stl: a silo (cylinder r=20 mm, z 40..80 mm) on a cone down to an r=6 mm
outlet at z=20 mm, 24 facets around. face.stl: a flat 24-gon insertion face
(r=15 mm) at z=75 mm, normal pointing down.
"""

import math
from pathlib import Path

HERE = Path(__file__).parent
N = 24


def ring(r, z):
    return [
        (r * math.cos(2 * math.pi * k / N), r * math.sin(2 * math.pi * k / N), z) for k in range(N)
    ]


def band(lower, upper):
    tris = []
    for k in range(N):
        a, b = lower[k], lower[(k + 1) % N]
        c, d = upper[k], upper[(k + 1) % N]
        tris += [(a, b, d), (a, d, c)]
    return tris


def write(path, name, tris):
    lines = [f"solid {name}"]
    for a, b, c in tris:
        u = [b[i] - a[i] for i in range(3)]
        v = [c[i] - a[i] for i in range(3)]
        n = [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]]
        norm = math.sqrt(sum(x * x for x in n)) or 1.0
        lines.append("  facet normal " + " ".join(f"{x / norm:.6e}" for x in n))
        lines.append("    outer loop")
        for p in (a, b, c):
            lines.append("      vertex " + " ".join(f"{x:.6e}" for x in p))
        lines += ["    endloop", "  endfacet"]
    lines.append(f"endsolid {name}")
    path.write_text("\n".join(lines) + "\n")


outlet, shoulder, top = ring(0.006, 0.02), ring(0.02, 0.04), ring(0.02, 0.08)
write(HERE / "hopper.stl", "hopper", band(outlet, shoulder) + band(shoulder, top))
rim = ring(0.015, 0.075)
centre = (0.0, 0.0, 0.075)
write(HERE / "face.stl", "face", [(centre, rim[(k + 1) % N], rim[k]) for k in range(N)])
