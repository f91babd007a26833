"""Legacy VTK writer (``# vtk DataFile Version`` 5.1 or 4.2, ASCII or BINARY), for round-trip
tests and benchmark data; :mod:`granxr.io.vtk.legacy` reads what it writes.

Examples
--------
>>> import numpy as np
>>> from granxr.io.vtk.model import VTKData
>>> d = VTKData(kind="polydata", path="a.vtk", points=np.zeros((1, 3)))
>>> write_legacy(d).splitlines()[0]
b'# vtk DataFile Version 5.1'
"""

from __future__ import annotations

import numpy as np

from granxr.io.vtk.model import (
    VTK_LINE,
    VTK_POLY_LINE,
    VTK_POLY_VERTEX,
    VTK_POLYGON,
    VTK_QUAD,
    VTK_TRIANGLE,
    VTK_TRIANGLE_STRIP,
    VTK_VERTEX,
    VTKData,
)

__all__ = ["write_legacy"]

_KINDS = {
    "POLYDATA": "polydata",
    "UNSTRUCTURED_GRID": "unstructured_grid",
    "RECTILINEAR_GRID": "rectilinear_grid",
    "STRUCTURED_GRID": "structured_grid",
    "STRUCTURED_POINTS": "structured_points",
}
_POLY_SETS = ("VERTICES", "LINES", "POLYGONS", "TRIANGLE_STRIPS")


_TYPE_NAMES = {
    "u1": "unsigned_char",
    "i1": "char",
    "u2": "unsigned_short",
    "i2": "short",
    "u4": "unsigned_int",
    "i4": "int",
    "u8": "vtktypeuint64",
    "i8": "vtktypeint64",
    "f4": "float",
    "f8": "double",
}
_POLY_OF_TYPE = {
    VTK_VERTEX: "VERTICES",
    VTK_POLY_VERTEX: "VERTICES",
    VTK_LINE: "LINES",
    VTK_POLY_LINE: "LINES",
    VTK_TRIANGLE: "POLYGONS",
    VTK_QUAD: "POLYGONS",
    VTK_POLYGON: "POLYGONS",
    VTK_TRIANGLE_STRIP: "TRIANGLE_STRIPS",
}


def _type_name(arr: np.ndarray) -> str:
    key = arr.dtype.kind + str(arr.dtype.itemsize)
    if key not in _TYPE_NAMES:
        raise TypeError(f"cannot write arrays of dtype {arr.dtype} to legacy VTK")
    return _TYPE_NAMES[key]


def _block(arr: np.ndarray, binary: bool, per_line: int = 9) -> bytes:
    flat = np.ascontiguousarray(arr).ravel()
    if binary:
        return flat.astype(flat.dtype.newbyteorder(">")).tobytes() + b"\n"
    if flat.size == 0:
        return b""
    # shortest formats that round-trip exactly
    fmt = ("%.9g" if flat.dtype.itemsize == 4 else "%.17g") if flat.dtype.kind == "f" else "%d"
    pad = (-flat.size) % per_line
    text = "\n".join(
        " ".join(fmt % v for v in row)
        for row in np.array_split(flat, max(1, (flat.size + pad) // per_line))
    )
    return text.encode() + b"\n"


def write_legacy(data: VTKData, *, binary: bool = False, version: str = "5.1") -> bytes:
    """Serialise polydata / unstructured / rectilinear data to legacy VTK bytes."""
    classic = version != "5.1"
    out = [
        f"# vtk DataFile Version {version}\n{data.title or 'written by granxr'}\n"
        f"{'BINARY' if binary else 'ASCII'}\n".encode()
    ]
    kinds = {v: k for k, v in _KINDS.items()}
    if data.kind not in ("polydata", "unstructured_grid", "rectilinear_grid"):
        raise TypeError(f"cannot write {data.kind!r} as legacy VTK")
    out.append(f"DATASET {kinds[data.kind]}\n".encode())

    def cells(keyword: str, offsets: np.ndarray, conn: np.ndarray) -> None:
        n = offsets.size - 1
        if classic:
            sizes = np.diff(offsets)
            flat = np.insert(conn.astype(np.int32), offsets[:-1], sizes.astype(np.int32))
            out.append(f"{keyword} {n} {flat.size}\n".encode())
            out.append(_block(flat.astype(np.int32), binary))
        else:
            out.append(f"{keyword} {n + 1} {conn.size}\nOFFSETS vtktypeint64\n".encode())
            out.append(_block(offsets.astype(np.int64), binary))
            out.append(b"CONNECTIVITY vtktypeint64\n")
            out.append(_block(conn.astype(np.int64), binary))

    if data.kind == "rectilinear_grid":
        x, y, z = data.coordinates
        out.append(f"DIMENSIONS {x.size} {y.size} {z.size}\n".encode())
        for axis, c in zip("XYZ", (x, y, z), strict=True):
            out.append(f"{axis}_COORDINATES {c.size} {_type_name(c)}\n".encode())
            out.append(_block(c, binary))
    else:
        out.append(f"POINTS {data.n_points} {_type_name(data.points)}\n".encode())
        out.append(_block(data.points, binary))
        if data.kind == "polydata":
            for keyword in _POLY_SETS:
                sel = np.array(
                    [_POLY_OF_TYPE.get(int(t)) == keyword for t in data.cell_types], bool
                )
                if not sel.any():
                    continue
                sizes = np.diff(data.offsets)[sel]
                starts = data.offsets[:-1][sel]
                conn = np.concatenate(
                    [data.connectivity[s : s + k] for s, k in zip(starts, sizes, strict=True)]
                )
                cells(keyword, np.concatenate([[0], np.cumsum(sizes)]), conn)
        elif data.n_cells:
            cells("CELLS", data.offsets, data.connectivity)
            out.append(f"CELL_TYPES {data.n_cells}\n".encode())
            out.append(_block(data.cell_types.astype(np.int32), binary))
    for section, arrays, n in (
        ("POINT_DATA", data.point_data, data.n_points),
        ("CELL_DATA", data.cell_data, data.n_cells),
    ):
        if not arrays:
            continue
        out.append(f"{section} {n}\nFIELD FieldData {len(arrays)}\n".encode())
        for name, arr in arrays.items():
            ncomp = 1 if arr.ndim == 1 else arr.shape[1]
            out.append(f"{name} {ncomp} {arr.shape[0]} {_type_name(arr)}\n".encode())
            out.append(_block(arr, binary))
    return b"".join(out)
