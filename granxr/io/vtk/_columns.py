"""Dump column names and order of a particle VTK file (for :mod:`granxr.io.vtk.particles`).

``v`` -> ``vx vy vz``, ``c_str[1-3]`` -> ``c_str[1] c_str[2] c_str[3]``, ``radii`` ->
``radius`` (see the module docstring there), and the column order of the
``dump ... custom/vtk`` command of the deck that wrote the files.
"""

from __future__ import annotations

import fnmatch
import glob
import os
import re
from collections.abc import Sequence

import numpy as np

from granxr.io.vtk.model import VTKData

_VECTORS = {
    "v": "v",
    "f": "f",
    "omega": "omega",
    "i": "i",
    "tq": "tq",
    "angmom": "angmom",
    "mu": "mu",
    "velocity_lin": "v",
    "velocity_ang": "omega",
    "force": "f",
    "torque": "tq",
}
_RENAMED = {"radii": "radius"}
_RANGE = re.compile(r"^(.*)\[(\d+)-(\d+)\]$")
_LEADING = ("mol", "type", "element", "proc")


POINTS = "__points__"


def column_specs(data: VTKData) -> list[tuple[str, str, int | None]]:
    """(dump column, VTK array, component) for every column a particle file holds."""
    specs: list[tuple[str, str, int | None]] = [(c, POINTS, k) for k, c in enumerate("xyz")]
    for name, arr in data.point_data.items():
        if name == "id":
            continue
        if arr.ndim == 1:
            specs.append((_RENAMED.get(name, name), name, None))
            continue
        k = arr.shape[1]
        m = _RANGE.match(name)
        if name in _VECTORS and k == 3:
            names = [f"{_VECTORS[name]}{c}" for c in "xyz"]
        elif m and int(m.group(3)) - int(m.group(2)) + 1 == k:
            names = [f"{m.group(1)}[{j}]" for j in range(int(m.group(2)), int(m.group(3)) + 1)]
        else:
            names = [f"{name}[{j + 1}]" for j in range(k)]
        specs.extend((col, name, j) for j, col in enumerate(names))
    return specs


def column(data: VTKData, vtk_name: str, comp: int | None) -> np.ndarray:
    """The values of one column (component ``comp`` of the array, or the points)."""
    arr = data.points if vtk_name == POINTS else data.point_data[vtk_name]
    return arr if comp is None else arr[:, comp]


def find_near(paths: Sequence[str], pattern: str) -> list[str]:
    """Files matching ``pattern`` in the folder of ``paths[0]`` and up to two folders above."""
    seen, found = set(), []
    folder = os.path.dirname(os.path.abspath(paths[0]))
    for _ in range(3):
        for p in sorted(glob.glob(os.path.join(folder, pattern))):
            if p not in seen and os.path.isfile(p):
                seen.add(p)
                found.append(p)
        folder = os.path.dirname(folder)
    return found


def read_deck_order(deck: str, files: Sequence[str]) -> tuple[list[str] | None, str | None]:
    """Column order of the ``custom/vtk`` dump that wrote ``files`` (and the boundary)."""
    try:
        with open(deck, errors="replace") as f:
            text = f.read()
    except OSError:
        return None, None
    order = boundary = None
    base = os.path.dirname(os.path.abspath(deck))
    target = os.path.abspath(files[0])
    for raw in text.splitlines():
        tokens = raw.split("#", 1)[0].split()
        if len(tokens) >= 4 and tokens[0] == "boundary":
            boundary = " ".join(t if len(t) == 2 else t * 2 for t in tokens[1:4])
        if len(tokens) >= 6 and tokens[0] == "dump" and tokens[3] in ("custom/vtk", "custom/vtm"):
            pattern = os.path.join(base, tokens[5]).replace("%", "*")
            if fnmatch.fnmatch(target, pattern) or fnmatch.fnmatch(
                target, os.path.splitext(pattern)[0] + ".*"
            ):
                args = tokens[6:]
                if tokens[3] == "custom/vtm" and "particle_properties" in args:
                    args = args[args.index("particle_properties") + 1 :]
                order = list(dict.fromkeys(a for a in args if a != "id"))
    return order, boundary


def order_columns(names: list[str], deck_order: list[str] | None) -> list[str]:
    """The deck's order when known, else ``mol type element proc``, ``x y z``, file order."""
    if deck_order:
        known = [n for n in deck_order if n in names]
        return known + [n for n in names if n not in known]
    lead = [n for n in _LEADING if n in names]
    pos = [n for n in "xyz" if n in names]
    return lead + pos + [n for n in names if n not in lead and n not in pos]
