"""The one VTK XML writer (``.vtu``, ``.vtp``, ``.vtr``): :func:`write_xml`.

Used by :func:`granxr.io.vtk.write_vtk` and by the ParaView export
:func:`granxr.io.vtk.write.to_vtk`. Arrays are written as ascii text, inline
base64 (``format="binary"``, the encoding LIGGGHTS itself uses) or raw appended
data, uncompressed or zlib-compressed in blocks, after a ``UInt32`` or
``UInt64`` header; field data (``TimeValue``, ``timestep``) and the active
``Scalars``/``Vectors`` of point and cell data are written as ParaView reads them.
:mod:`granxr.io.vtk.xml` reads every variant back.
"""

from __future__ import annotations

import base64
import zlib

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

__all__ = ["write_xml", "escape"]

_XML_TYPES = {
    "i1": "Int8", "u1": "UInt8", "i2": "Int16", "u2": "UInt16", "i4": "Int32", "u4": "UInt32",
    "i8": "Int64", "u8": "UInt64", "f4": "Float32", "f8": "Float64",
}  # fmt: skip
_HEADERS = {"UInt32": "<u4", "UInt64": "<u8"}
_FILE_TYPES = {
    "unstructured_grid": "UnstructuredGrid",
    "polydata": "PolyData",
    "rectilinear_grid": "RectilinearGrid",
}


def escape(text: str) -> str:
    """``text`` as an XML attribute value (``&``, ``"``, ``<``, ``>`` escaped).

    Examples
    --------
    >>> escape('a<"b">')
    'a&lt;&quot;b&quot;&gt;'
    """
    return (
        text.replace("&", "&amp;").replace('"', "&quot;").replace("<", "&lt;").replace(">", "&gt;")
    )


def _as_vtk(arr: np.ndarray) -> tuple[np.ndarray, str]:
    """The array as a VTK type: bool as UInt8, any other unknown type as Float64; 2-D."""
    arr = np.asarray(arr)
    if arr.dtype.kind == "b":
        arr = arr.astype(np.uint8)
    key = f"{arr.dtype.kind}{arr.dtype.itemsize}"
    if key not in _XML_TYPES:
        arr, key = arr.astype(np.float64), "f8"
    if arr.ndim > 2:
        arr = arr.reshape(arr.shape[0], -1)
    return arr, _XML_TYPES[key]


def write_xml(
    data: VTKData,
    *,
    encoding: str = "binary",
    compressor: str | None = "zlib",
    header_type: str = "UInt32",
    appended: bool = False,
    block_size: int = 32768,
) -> bytes:
    """Serialise polydata, unstructured or rectilinear data to VTK XML bytes.

    Parameters
    ----------
    data : VTKData
        ``kind`` ``"polydata"``, ``"unstructured_grid"`` or ``"rectilinear_grid"``;
        its ``field_data`` becomes ``<FieldData>`` (one tuple per row).
    encoding : {"binary", "ascii"}
        base64 (inline, or raw when ``appended``) or text.
    compressor : {"zlib", None}
        zlib blocks of ``block_size`` bytes (binary only).
    header_type : {"UInt32", "UInt64"}
        Integer type of the binary block headers.
    appended : bool
        Raw ``<AppendedData>`` instead of inline base64 (binary only).
    block_size : int
        Uncompressed size of a zlib block.

    Returns
    -------
    bytes

    Raises
    ------
    TypeError
        Another kind of data (structured grid, multiblock).

    Examples
    --------
    >>> import numpy as np
    >>> d = VTKData(kind="unstructured_grid", path="mem", points=np.zeros((2, 3)),
    ...             connectivity=np.arange(2), offsets=np.arange(3),
    ...             cell_types=np.ones(2, np.uint8), field_data={"TimeValue": np.array([0.5])})
    >>> text = write_xml(d, compressor=None, header_type="UInt64")
    >>> text.startswith(b'<?xml version="1.0"?>'), b"<FieldData>" in text
    (True, True)
    """
    ftype = _FILE_TYPES.get(data.kind)
    if ftype is None:
        raise TypeError(f"cannot write {data.kind!r} as VTK XML")
    if header_type not in _HEADERS:
        raise ValueError(f"header_type must be 'UInt32' or 'UInt64', not {header_type!r}")
    hdt = np.dtype(_HEADERS[header_type])
    blobs: list[bytes] = []
    offset = [0]

    def encode(arr: np.ndarray) -> tuple[bytes, bytes]:
        raw = np.ascontiguousarray(arr).astype(arr.dtype.newbyteorder("<"), copy=False).tobytes()
        if compressor:
            chunks = [raw[i : i + block_size] for i in range(0, len(raw), block_size)] or [b""]
            packed = [zlib.compress(c) for c in chunks] if raw else []
            last = len(chunks[-1]) if raw else 0
            header = np.array([len(packed), block_size, last, *map(len, packed)], hdt).tobytes()
            return header, b"".join(packed)
        return np.array([len(raw)], hdt).tobytes(), raw

    def array_xml(name: str, arr: np.ndarray, tuples: bool = False) -> str:
        arr, vtk_type = _as_vtk(arr)
        # scalars: VTK's default of one component (meshio reads an explicit 1 as (n, 1))
        comps = "" if arr.ndim == 1 else f' NumberOfComponents="{arr.shape[1]}"'
        head = f'<DataArray type="{vtk_type}" Name="{escape(name)}"{comps}' + (
            f' NumberOfTuples="{arr.shape[0]}"' if tuples else ""
        )
        if encoding == "ascii":
            fmt = "%.17g" if arr.dtype.kind == "f" else "%d"
            body = " ".join(fmt % v for v in np.ravel(arr))
            return f'{head} format="ascii">\n{body}\n</DataArray>\n'
        header, payload = encode(arr)
        if appended:
            blobs.append(header + payload)
            off = offset[0]
            offset[0] += len(header) + len(payload)
            return f'{head} format="appended" offset="{off}"/>\n'
        text = (base64.b64encode(header) + base64.b64encode(payload)).decode()
        return f'{head} format="binary">\n{text}\n</DataArray>\n'

    def cells_xml(tag: str, offsets: np.ndarray, conn: np.ndarray, types=None) -> str:
        parts = [array_xml("connectivity", conn.astype(np.int64)),
                 array_xml("offsets", offsets[1:].astype(np.int64))]  # fmt: skip
        if types is not None:
            parts.append(array_xml("types", types.astype(np.uint8)))
        return f"<{tag}>\n{''.join(parts)}</{tag}>\n"

    def data_xml(tag: str, arrays: dict[str, np.ndarray]) -> str:
        scalars = next((n for n, a in arrays.items() if np.ndim(a) == 1), None)
        vectors = next(
            (n for n, a in arrays.items() if np.ndim(a) == 2 and np.shape(a)[1] == 3), None
        )
        active = (f' Scalars="{escape(scalars)}"' if scalars else "") + (
            f' Vectors="{escape(vectors)}"' if vectors else ""
        )
        body = "".join(array_xml(n, a) for n, a in arrays.items())
        return f"<{tag}{active}>\n{body}</{tag}>\n"

    body = []
    if data.field_data:
        body.append("<FieldData>\n")
        body.extend(array_xml(n, a, tuples=True) for n, a in data.field_data.items())
        body.append("</FieldData>\n")
    if data.kind == "rectilinear_grid":
        dims = [c.size for c in data.coordinates]
        extent = " ".join(f"0 {d - 1}" for d in dims)
        body.append(f'<Piece Extent="{extent}">\n<Coordinates>\n')
        body.extend(
            array_xml(f"{c}_coordinates", a) for c, a in zip("xyz", data.coordinates, strict=True)
        )
        body.append("</Coordinates>\n")
        grid_open = f'<RectilinearGrid WholeExtent="{extent}">\n'
    else:
        grid_open = f"<{ftype}>\n"
        if data.kind == "unstructured_grid":
            n_points, n_cells = data.n_points, data.n_cells
            body.append(f'<Piece NumberOfPoints="{n_points}" NumberOfCells="{n_cells}">\n')
        else:
            kinds = data.cell_types
            sets = {"Verts": np.isin(kinds, [VTK_VERTEX, VTK_POLY_VERTEX]),
                    "Lines": np.isin(kinds, [VTK_LINE, VTK_POLY_LINE]),
                    "Polys": np.isin(kinds, [VTK_TRIANGLE, VTK_QUAD, VTK_POLYGON]),
                    "Strips": kinds == VTK_TRIANGLE_STRIP}  # fmt: skip
            counts = " ".join(f'NumberOf{t}="{int(m.sum())}"' for t, m in sets.items())
            body.append(f'<Piece NumberOfPoints="{data.n_points}" {counts}>\n')
        body.append("<Points>\n" + array_xml("Points", data.points) + "</Points>\n")
        if data.kind == "unstructured_grid":
            body.append(cells_xml("Cells", data.offsets, data.connectivity, data.cell_types))
        else:
            sizes = np.diff(data.offsets)
            for tag, mask in sets.items():
                if not mask.any():
                    continue
                if mask.all():  # one kind of cell (a triangle mesh): the arrays as they are
                    offsets, conn = data.offsets - data.offsets[0], data.connectivity
                else:
                    conn = np.concatenate(
                        [
                            data.connectivity[s : s + k]
                            for s, k in zip(data.offsets[:-1][mask], sizes[mask], strict=True)
                        ]
                    )
                    offsets = np.concatenate([[0], np.cumsum(sizes[mask])])
                body.append(cells_xml(tag, offsets, conn))
    body.append(data_xml("PointData", data.point_data) + data_xml("CellData", data.cell_data))
    body.append("</Piece>\n")
    comp = ' compressor="vtkZLibDataCompressor"' if (compressor and encoding != "ascii") else ""
    head = (
        f'<?xml version="1.0"?>\n<VTKFile type="{ftype}" version="1.0" '
        f'byte_order="LittleEndian" header_type="{header_type}"{comp}>\n{grid_open}'
    )
    text = head + "".join(body) + f"</{ftype}>\n"
    if appended and blobs:
        return (
            (text + '<AppendedData encoding="raw">\n_').encode()
            + b"".join(blobs)
            + (b"\n</AppendedData>\n</VTKFile>\n")
        )
    return (text + "</VTKFile>\n").encode()
