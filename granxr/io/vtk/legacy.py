"""Legacy VTK reader (``# vtk DataFile Version`` 2.0 - 5.1, ASCII and BINARY).

Used through :func:`granxr.io.vtk.read_vtk`. The file is read once into memory;
section headers are found by a cursor, and each numeric block is parsed in one
call (pandas' C tokenizer for big ASCII blocks, ``numpy.frombuffer`` for
big-endian BINARY blocks).
"""

from __future__ import annotations

import re
from urllib.parse import unquote

import numpy as np

from granxr._cache import LRUCache
from granxr.errors import VTKFormatError
from granxr.io.vtk.legacy_write import _KINDS, _POLY_SETS, write_legacy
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
    file_key,
    parse_numbers,
)

__all__ = ["read_legacy", "write_legacy"]

_TYPES = {
    "unsigned_char": "u1",
    "char": "i1",
    "unsigned_short": "u2",
    "short": "i2",
    "unsigned_int": "u4",
    "int": "i4",
    "unsigned_long": "u8",
    "long": "i8",
    "float": "f4",
    "double": "f8",
    "vtkidtype": "i4",
    "vtktypeint8": "i1",
    "vtktypeuint8": "u1",
    "vtktypeint16": "i2",
    "vtktypeuint16": "u2",
    "vtktypeint32": "i4",
    "vtktypeuint32": "u4",
    "vtktypeint64": "i8",
    "vtktypeuint64": "u8",
    "vtktypefloat32": "f4",
    "vtktypefloat64": "f8",
}
# a line whose first token starts with a letter is a section or array header
# (numbers never do, except nan/inf, which are skipped explicitly)
_HEADER = re.compile(rb"\n[ \t]*([A-Za-z_]\S*)")
_NOT_HEADERS = (b"nan", b"inf", b"infinity")
# per-file structure keyed by file_key (path, size, mtime): a rewritten file is parsed afresh
_BLOCK_ENDS = LRUCache(max_bytes=4 << 20)


class _Cursor:
    """Walks the file: text lines for headers, numeric blocks for data."""

    def __init__(
        self, path: str, raw: bytes, pos: int, binary: bool, ends: dict[int, int] | None = None
    ) -> None:
        self.path, self.raw, self.pos, self.binary = path, raw, pos, binary
        # block start -> start of the next header, remembered per file (see _BLOCK_ENDS)
        self.ends = {} if ends is None else ends

    def lineno(self, pos: int | None = None) -> int:
        return self.raw.count(b"\n", 0, self.pos if pos is None else pos) + 1

    def fail(self, message: str, pos: int | None = None) -> VTKFormatError:
        return VTKFormatError(message, path=self.path, line=self.lineno(pos))

    def line(self) -> str | None:
        """Next non-blank line (stripped), or None at the end of the file."""
        raw, n = self.raw, len(self.raw)
        while self.pos < n:
            end = raw.find(b"\n", self.pos)
            if end < 0:
                end = n
            text = raw[self.pos : end].strip()
            self.pos = end + 1
            if text:
                return text.decode("latin-1")
        return None

    def peek(self) -> str | None:
        pos = self.pos
        try:
            return self.line()
        finally:
            self.pos = pos

    def skip_metadata(self) -> None:
        """Skip a 5.1 ``METADATA`` block: it ends at the first blank line."""
        raw, n = self.raw, len(self.raw)
        while self.pos < n:
            end = raw.find(b"\n", self.pos)
            end = n if end < 0 else end
            text = raw[self.pos : end].strip()
            self.pos = end + 1
            if not text:
                return

    def values(self, n: int, type_name: str, what: str) -> np.ndarray:
        dtype = _dtype(type_name, self)
        if n < 0:
            raise self.fail(f"{what}: negative count {n}")
        start = self.pos
        if self.binary:
            big = dtype.newbyteorder(">")
            nbytes = n * big.itemsize
            if start + nbytes > len(self.raw):
                raise self.fail(
                    f"{what}: truncated binary data (need {nbytes} bytes, "
                    f"{len(self.raw) - start} left)",
                    start,
                )
            arr = np.frombuffer(self.raw, big, count=n, offset=start).astype(dtype)
            self.pos = start + nbytes
            return arr
        end = self._next_header(start)
        arr = parse_numbers(self.raw[start:end], dtype, path=self.path, what=what)
        if arr.size != n:
            raise self.fail(f"{what}: expected {n} values, found {arr.size}", start)
        self.pos = end
        return arr

    def skip(self, n: int, type_name: str, what: str) -> None:
        """Move past a block without parsing it (arrays that were not asked for)."""
        if self.binary:
            nbytes = n * _dtype(type_name, self).itemsize
            if self.pos + nbytes > len(self.raw):
                raise self.fail(f"{what}: truncated binary data")
            self.pos += nbytes
        else:
            self.pos = self._next_header(self.pos)

    def _next_header(self, start: int) -> int:
        end = self.ends.get(start)
        if end is None:
            end = self.ends[start] = self._scan_header(start)
        return end

    def _scan_header(self, start: int) -> int:
        pos = max(start - 1, 0)
        while True:
            m = _HEADER.search(self.raw, pos)
            if m is None:
                return len(self.raw)
            token = m.group(1).lower()
            if not any(token.startswith(t) and len(token) <= len(t) + 5 for t in _NOT_HEADERS):
                return m.start() + 1
            pos = m.end()


def _dtype(type_name: str, cur: _Cursor) -> np.dtype:
    try:
        return np.dtype(_TYPES[type_name.lower()])
    except KeyError:
        raise cur.fail(f"unsupported data type {type_name!r}") from None


def _int(tokens: list[str], i: int, cur: _Cursor, line: str) -> int:
    try:
        return int(tokens[i])
    except (IndexError, ValueError):
        raise cur.fail(f"malformed header line {line!r}") from None


def _name(token: str) -> str:
    return unquote(token) if "%" in token else token


def _decode_classic(flat: np.ndarray, n: int, cur: _Cursor, what: str):
    """Classic ``n size`` layout (``k i1 .. ik`` per cell) -> offsets, connectivity."""
    flat = flat.astype(np.int64, copy=False)
    if n == 0:
        return np.zeros(1, np.int64), np.zeros(0, np.int64)
    k = int(flat[0])
    if k >= 0 and flat.size == n * (k + 1) and np.all(flat[:: k + 1] == k):
        conn = flat.reshape(n, k + 1)[:, 1:].ravel()
        return np.arange(n + 1, dtype=np.int64) * k, conn
    offsets = np.zeros(n + 1, np.int64)
    keep = np.ones(flat.size, bool)
    pos = 0
    for c in range(n):  # mixed cell sizes: rare, a loop is fine
        if pos >= flat.size:
            raise cur.fail(f"{what}: cell list shorter than its {n} cells")
        size = int(flat[pos])
        keep[pos] = False
        offsets[c + 1] = offsets[c] + size
        pos += size + 1
    if pos != flat.size:
        raise cur.fail(f"{what}: cell list size {flat.size} does not match its {n} cells")
    return offsets, flat[keep]


def _poly_types(set_name: str, sizes: np.ndarray) -> np.ndarray:
    if set_name == "VERTICES":
        return np.where(sizes == 1, VTK_VERTEX, VTK_POLY_VERTEX).astype(np.uint8)
    if set_name == "LINES":
        return np.where(sizes == 2, VTK_LINE, VTK_POLY_LINE).astype(np.uint8)
    if set_name == "POLYGONS":
        return np.select([sizes == 3, sizes == 4], [VTK_TRIANGLE, VTK_QUAD], VTK_POLYGON).astype(
            np.uint8
        )
    return np.full(sizes.shape, VTK_TRIANGLE_STRIP, np.uint8)


def _split_header(raw: bytes, path: str):
    lines = []
    pos = 0
    for _ in range(3):
        end = raw.find(b"\n", pos)
        if end < 0:
            raise VTKFormatError(
                "truncated legacy header (needs version, title and format lines)", path=path
            )
        lines.append(raw[pos:end].decode("latin-1").strip())
        pos = end + 1
    version_line, title, fmt = lines
    m = re.search(r"Version\s+(\S+)", version_line, re.I)
    version = m.group(1) if m else ""
    fmt = fmt.upper()
    if fmt not in ("ASCII", "BINARY"):
        raise VTKFormatError(
            f"third line must be ASCII or BINARY, found {fmt!r}", path=path, line=3
        )
    return version, title, fmt == "BINARY", pos


def read_legacy(path: str, raw: bytes, *, arrays=None, geometry: bool | str = True) -> VTKData:
    """Parse the bytes of a legacy VTK file; see :func:`granxr.io.vtk.read_vtk`."""

    def wanted(name: str) -> bool:
        return arrays is None or name in arrays

    version, title, binary, pos = _split_header(raw, path)
    identity = file_key(path)
    cur = _Cursor(path, raw, pos, binary, _BLOCK_ENDS.get(identity))
    first = cur.line()
    if first is None:
        raise VTKFormatError("no DATASET line", path=path)
    tokens = first.split()
    if tokens[0].upper() == "FIELD":  # a file with only field data
        kind = "field"
        cur.pos = pos
    elif tokens[0].upper() != "DATASET" or len(tokens) < 2:
        raise cur.fail(f"expected 'DATASET <type>', found {first!r}")
    else:
        kind = _KINDS.get(tokens[1].upper())
        if kind is None:
            raise cur.fail(
                f"unknown or unsupported dataset type {tokens[1]!r} (supported: "
                f"{', '.join(_KINDS)})"
            )

    out = VTKData(kind=kind, path=path, title=title, version=version)
    cell_sets: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    cell_types = None
    coords: list[np.ndarray | None] = [None, None, None]
    dims = origin = spacing = None
    target: dict[str, np.ndarray] | None = None
    target_n = 0
    target_name = ""

    while (line := cur.line()) is not None:
        line_start = cur.pos
        tokens = line.split()
        key = tokens[0].upper()
        if key == "POINTS":
            n = _int(tokens, 1, cur, line)
            if len(tokens) < 3:
                raise cur.fail(f"malformed header line {line!r}")
            if geometry:
                out.points = cur.values(3 * n, tokens[2], "POINTS").reshape(n, 3)
            else:  # a zero-memory stand-in with the right shape and dtype
                cur.skip(3 * n, tokens[2], "POINTS")
                out.points = np.broadcast_to(np.array(np.nan, _dtype(tokens[2], cur)), (n, 3))
        elif key in _POLY_SETS or key == "CELLS":
            a, b = _int(tokens, 1, cur, line), _int(tokens, 2, cur, line)
            nxt = cur.peek()
            if geometry is not True:  # cells are skipped for False and "points"
                if nxt is not None and nxt.split()[0].upper() == "OFFSETS":
                    off = cur.line().split()
                    cur.skip(a, off[1] if len(off) > 1 else "vtktypeint64", key)
                    con = cur.line().split()
                    cur.skip(b, con[1] if len(con) > 1 else "vtktypeint64", key)
                else:
                    cur.skip(b, "int", key)
                continue
            if nxt is not None and nxt.split()[0].upper() == "OFFSETS":
                off_line = cur.line().split()
                offsets = cur.values(
                    a, off_line[1] if len(off_line) > 1 else "vtktypeint64", f"{key} OFFSETS"
                ).astype(np.int64, copy=False)
                conn_line = cur.line()
                if conn_line is None or conn_line.split()[0].upper() != "CONNECTIVITY":
                    raise cur.fail(
                        f"{key}: expected CONNECTIVITY after OFFSETS, found {conn_line!r}"
                    )
                ctoks = conn_line.split()
                conn = cur.values(
                    b, ctoks[1] if len(ctoks) > 1 else "vtktypeint64", f"{key} CONNECTIVITY"
                ).astype(np.int64, copy=False)
                if a < 1 and b:
                    raise cur.fail(f"{key}: no offsets for {b} connectivity entries")
                if a >= 1 and (offsets[0] != 0 or offsets[-1] != b or np.any(np.diff(offsets) < 0)):
                    raise cur.fail(f"{key}: offsets do not describe {b} connectivity entries")
                if a == 0:
                    offsets = np.zeros(1, np.int64)
            else:
                flat = cur.values(b, "int", key)
                offsets, conn = _decode_classic(flat, a, cur, key)
            cell_sets[key] = (offsets, conn)
        elif key == "CELL_TYPES":
            n = _int(tokens, 1, cur, line)
            if geometry is not True:
                cur.skip(n, "int", key)
                continue
            cell_types = cur.values(n, "int", "CELL_TYPES").astype(np.uint8)
        elif key == "DIMENSIONS":
            dims = tuple(_int(tokens, i, cur, line) for i in (1, 2, 3))
        elif key in ("ORIGIN", "SPACING", "ASPECT_RATIO"):
            try:
                vec = tuple(float(t) for t in tokens[1:4])
            except ValueError:
                raise cur.fail(f"malformed header line {line!r}") from None
            if key == "ORIGIN":
                origin = vec
            else:
                spacing = vec
        elif key in ("X_COORDINATES", "Y_COORDINATES", "Z_COORDINATES"):
            n = _int(tokens, 1, cur, line)
            axis = "XYZ".index(key[0])
            coords[axis] = cur.values(n, tokens[2] if len(tokens) > 2 else "float", key)
        elif key in ("POINT_DATA", "CELL_DATA"):
            target_n = _int(tokens, 1, cur, line)
            target_name = key
            target = out.point_data if key == "POINT_DATA" else out.cell_data
        elif key == "FIELD":
            n_arrays = _int(tokens, 2, cur, line)
            dest = out.field_data if target is None else target
            for _ in range(n_arrays):
                header = cur.line()
                if header is None:
                    raise cur.fail(f"truncated FIELD: expected {n_arrays} arrays")
                parts = header.split()
                if parts[0].upper() == "METADATA":
                    cur.skip_metadata()
                    header = cur.line()
                    if header is None:
                        raise cur.fail(f"truncated FIELD: expected {n_arrays} arrays")
                    parts = header.split()
                if parts[0] == "NULL_ARRAY":
                    continue
                if len(parts) < 4:
                    raise cur.fail(f"malformed FIELD array header {header!r}")
                name = _name(parts[0])
                ncomp, ntup = _int(parts, 1, cur, header), _int(parts, 2, cur, header)
                if target is not None and ntup != target_n:
                    raise cur.fail(
                        f"FIELD array {name!r} has {ntup} tuples but {target_name} "
                        f"declares {target_n}"
                    )
                if not wanted(name):
                    cur.skip(ncomp * ntup, parts[3], f"FIELD array {name!r}")
                    continue
                values = cur.values(ncomp * ntup, parts[3], f"FIELD array {name!r}")
                dest[name] = values.reshape(ntup, ncomp) if ncomp > 1 else values
        elif key in (
            "SCALARS",
            "VECTORS",
            "NORMALS",
            "TENSORS",
            "TEXTURE_COORDINATES",
            "COLOR_SCALARS",
        ):
            if target is None:
                raise cur.fail(f"{key} before POINT_DATA/CELL_DATA")
            name = _name(tokens[1]) if len(tokens) > 1 else key.lower()
            if key == "SCALARS":
                type_name = tokens[2] if len(tokens) > 2 else "float"
                ncomp = _int(tokens, 3, cur, line) if len(tokens) > 3 else 1
                nxt = cur.peek()
                if nxt is not None and nxt.split()[0].upper() == "LOOKUP_TABLE":
                    cur.line()
            elif key == "TEXTURE_COORDINATES":
                ncomp = _int(tokens, 2, cur, line)
                type_name = tokens[3] if len(tokens) > 3 else "float"
            elif key == "COLOR_SCALARS":
                ncomp = _int(tokens, 2, cur, line)
                type_name = "unsigned_char" if binary else "float"
            else:
                ncomp = 9 if key == "TENSORS" else 3
                type_name = tokens[2] if len(tokens) > 2 else "float"
            if not wanted(name):
                cur.skip(ncomp * target_n, type_name, f"{key} {name!r}")
                continue
            values = cur.values(ncomp * target_n, type_name, f"{key} {name!r}")
            target[name] = values.reshape(target_n, ncomp) if ncomp > 1 else values
        elif key == "LOOKUP_TABLE":  # a colour table of its own: read past it
            size = _int(tokens, 2, cur, line)
            cur.values(4 * size, "unsigned_char" if binary else "float", "LOOKUP_TABLE")
        elif key == "METADATA":
            cur.skip_metadata()
        else:
            raise cur.fail(f"unknown section {tokens[0]!r}", line_start)

    _finish(out, cur, cell_sets, cell_types, coords, dims, origin, spacing, geometry is True)
    _BLOCK_ENDS.put(identity, cur.ends, 64 * len(cur.ends) + 64)
    if geometry is not True:
        return out
    if target is out.point_data and target_n != out.n_points:
        raise VTKFormatError(
            f"POINT_DATA declares {target_n} values for {out.n_points} points", path=path
        )
    for name, arr in out.cell_data.items():
        if out.kind in ("polydata", "unstructured_grid") and arr.shape[0] != out.n_cells:
            raise VTKFormatError(
                f"CELL_DATA array {name!r} has {arr.shape[0]} values for {out.n_cells} cells",
                path=path,
            )
    return out


def _finish(
    out: VTKData,
    cur: _Cursor,
    cell_sets,
    cell_types,
    coords,
    dims,
    origin,
    spacing,
    geometry: bool = True,
):
    path = out.path
    if out.kind == "polydata":
        offs, conns, types = [np.zeros(1, np.int64)], [], []
        n_conn = 0
        for set_name in _POLY_SETS:  # VTK numbers polydata cells in this order
            if set_name not in cell_sets:
                continue
            offsets, conn = cell_sets[set_name]
            offs.append(offsets[1:] + n_conn)
            conns.append(conn)
            types.append(_poly_types(set_name, np.diff(offsets)))
            n_conn += conn.size
        out.offsets = np.concatenate(offs)
        out.connectivity = np.concatenate(conns) if conns else np.zeros(0, np.int64)
        out.cell_types = np.concatenate(types) if types else np.zeros(0, np.uint8)
    elif out.kind == "unstructured_grid" and not geometry:
        pass
    elif out.kind == "unstructured_grid":
        if "CELLS" in cell_sets:
            out.offsets, out.connectivity = cell_sets["CELLS"]
        n_cells = out.offsets.size - 1
        if cell_types is None:
            if n_cells:
                raise VTKFormatError("UNSTRUCTURED_GRID without CELL_TYPES", path=path)
            cell_types = np.zeros(0, np.uint8)
        if cell_types.size != n_cells:
            raise VTKFormatError(f"{cell_types.size} CELL_TYPES for {n_cells} cells", path=path)
        out.cell_types = cell_types
    elif out.kind == "rectilinear_grid":
        if any(c is None for c in coords):
            raise VTKFormatError("RECTILINEAR_GRID needs X_, Y_ and Z_COORDINATES", path=path)
        out.coordinates = tuple(coords)
        out.dimensions = tuple(int(c.size) for c in coords)
        if dims is not None and tuple(dims) != out.dimensions:
            raise VTKFormatError(
                f"DIMENSIONS {dims} do not match coordinate counts {out.dimensions}", path=path
            )
        gx, gy, gz = np.meshgrid(*coords, indexing="ij")
        out.points = np.stack([g.ravel(order="F") for g in (gx, gy, gz)], axis=1)
    elif out.kind == "structured_points":
        if dims is None:
            raise VTKFormatError("STRUCTURED_POINTS without DIMENSIONS", path=path)
        origin = origin or (0.0, 0.0, 0.0)
        spacing = spacing or (1.0, 1.0, 1.0)
        axes = tuple(np.asarray(origin[i]) + spacing[i] * np.arange(dims[i]) for i in range(3))
        out.coordinates, out.dimensions = axes, tuple(dims)
        gx, gy, gz = np.meshgrid(*axes, indexing="ij")
        out.points = np.stack([g.ravel(order="F") for g in (gx, gy, gz)], axis=1)
    elif out.kind == "structured_grid":
        out.dimensions = tuple(dims) if dims is not None else None
    if out.connectivity.size and (
        out.connectivity.min() < 0 or out.connectivity.max() >= out.n_points
    ):
        raise VTKFormatError(
            f"cell connectivity refers to points outside 0..{out.n_points - 1}", path=path
        )
