"""The simulation box of a particle VTK series: ``boundingBox`` companions and ``Domain`` blocks.

For :mod:`granxr.io.vtk.particles`: ``chute_5000.vtk`` -> ``chute_boundingBox_5000.vtk``,
``dump0.vtu`` -> ``dumpboundingBox_0.vtr`` (or ``.pvtr``); a RECTILINEAR_GRID gives
lo/hi, one hexahedron a triclinic box (lo, hi, tilt xy xz yz).
"""

from __future__ import annotations

import os
import re

import numpy as np

from granxr.errors import VTKFormatError
from granxr.io.vtk.model import VTK_HEXAHEDRON, VTKData

_STEP = re.compile(r"(\d+)(?!.*\d)")
_BOX_EXTS = (".vtk", ".vtr", ".pvtr", ".vtu")


def box_from(data: VTKData):
    """(lo, hi, tilt or None) of a box file: a RECTILINEAR_GRID or one hexahedron."""
    if data.kind == "rectilinear_grid" and data.coordinates is not None:
        lo = np.array([c.min() for c in data.coordinates], float)
        hi = np.array([c.max() for c in data.coordinates], float)
        return lo, hi, None
    if data.n_points >= 8 and data.n_cells and data.cell_types[0] == VTK_HEXAHEDRON:
        corners = data.points[data.connectivity[data.offsets[0] : data.offsets[0] + 8]]
        return triclinic_box(corners.astype(float), data.path)
    raise VTKFormatError(
        "not a bounding-box file (neither RECTILINEAR_GRID nor one hexahedron)", path=data.path
    )


def triclinic_box(corners: np.ndarray, path: str):
    """lo, hi, tilt (xy, xz, yz) of a LAMMPS triclinic box from its 8 corners, any order.

    The box is lo + i*a + j*b + k*c with a = (lx, 0, 0), b = (xy, ly, 0),
    c = (xz, yz, lz): the corners are told apart by their z, then y, then x.
    """
    tol = 1e-9 * max(1.0, float(np.ptp(corners)))

    def lowest(points: np.ndarray, axis: int) -> tuple[np.ndarray, np.ndarray]:
        low = np.abs(points[:, axis] - points[:, axis].min()) <= tol
        return points[low], points[~low]

    bottom, top = lowest(corners, 2)
    front, back = lowest(bottom, 1)
    top_front, _ = lowest(top, 1)
    if not (len(bottom) == len(top) == 4 and len(front) == 2 and len(top_front) == 2):
        raise VTKFormatError("the bounding-box hexahedron is not a LAMMPS box", path=path)
    lo = front[np.argmin(front[:, 0])]
    a = front[np.argmax(front[:, 0])] - lo
    b = back[np.argmin(back[:, 0])] - lo
    c = top_front[np.argmin(top_front[:, 0])] - lo
    return lo, lo + np.array([a[0], b[1], c[2]]), np.array([b[0], c[0], c[1]])


def box_file(path: str) -> str | None:
    """The ``boundingBox`` companion of a particle file, or None."""
    folder, name = os.path.split(path)
    m = _STEP.search(name)
    if not m:
        return None
    prefix = name[: m.start()]
    for ext in _BOX_EXTS:
        candidate = os.path.join(folder, f"{prefix}boundingBox_{m.group(1)}{ext}")
        if os.path.exists(candidate):
            return candidate
    return None
