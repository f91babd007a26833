"""XML VTK reader (``.vtu .vtp .vtr .vts``, ``.pvtu .pvtp .pvtr``, ``.vtm``, ``.pvd``).

Used through :func:`granxr.io.vtk.read_vtk`; the writer is :mod:`granxr.io.vtk.xml_write`.
Raw appended data is cut out of the file before the XML is parsed (ElementTree
cannot hold binary bytes), and each DataArray is decoded on its own: ascii
text, inline base64, or appended raw/base64, with an optional zlib/lzma block
header (``UInt32``/``UInt64``).
"""

from __future__ import annotations

import binascii
import lzma
import os
import re
import xml.etree.ElementTree as ET
import zlib

import numpy as np

from granxr._cache import LRUCache
from granxr.errors import VTKFormatError
from granxr.io.vtk.model import (
    VTK_LINE,
    VTK_POLY_LINE,
    VTK_POLY_VERTEX,
    VTK_POLYGON,
    VTK_QUAD,
    VTK_TRIANGLE,
    VTK_TRIANGLE_STRIP,
    VTK_VERTEX,
    VTKBlock,
    VTKData,
    concat_pieces,
    file_key,
    parse_numbers,
    warn_missing_piece,
)

__all__ = ["read_xml"]

_TYPES = {
    "Int8": "i1",
    "UInt8": "u1",
    "Int16": "i2",
    "UInt16": "u2",
    "Int32": "i4",
    "UInt32": "u4",
    "Int64": "i8",
    "UInt64": "u8",
    "Float32": "f4",
    "Float64": "f8",
    "Char": "i1",
    "UChar": "u1",
}
_SERIAL = {
    "UnstructuredGrid": "unstructured_grid",
    "PolyData": "polydata",
    "RectilinearGrid": "rectilinear_grid",
    "StructuredGrid": "structured_grid",
}
_PARALLEL = {"P" + k: k for k in _SERIAL}
# per-file structure keyed by file_key (path, size, mtime): a rewritten file is parsed afresh
_TREES = LRUCache(max_bytes=32 << 20)
_POLY_SETS = (
    ("Verts", VTK_VERTEX, VTK_POLY_VERTEX),
    ("Lines", VTK_LINE, VTK_POLY_LINE),
    ("Polys", None, None),
    ("Strips", VTK_TRIANGLE_STRIP, VTK_TRIANGLE_STRIP),
)


class _Decoder:
    """Decodes the DataArrays of one file (knows its byte order, header type, compressor)."""

    def __init__(self, path: str, root: ET.Element, appended: bytes | None, appended_enc: str):
        self.path = path
        order = root.get("byte_order", "LittleEndian")
        self.order = "<" if order == "LittleEndian" else ">"
        header = root.get("header_type", "UInt32")
        if header not in ("UInt32", "UInt64"):
            raise self.fail(f"unsupported header_type {header!r}")
        self.header = np.dtype(self.order + _TYPES[header])
        self.compressor = root.get("compressor", "")
        if self.compressor not in ("", "vtkZLibDataCompressor", "vtkLZMADataCompressor"):
            raise self.fail(f"unsupported compressor {self.compressor!r} (zlib and lzma are)")
        self.appended, self.appended_enc = appended, appended_enc
        self.arrays, self.geometry = None, True
        self.source, self.slots = b"", []

    def fail(self, message: str) -> VTKFormatError:
        return VTKFormatError(message, path=self.path)

    def array(self, el: ET.Element, n_tuples: int | None = None) -> np.ndarray:
        name = el.get("Name", "")
        type_name = el.get("type", "")
        if type_name not in _TYPES:
            raise self.fail(f"DataArray {name!r}: unsupported type {type_name!r}")
        dtype = np.dtype(self.order + _TYPES[type_name])
        ncomp = int(el.get("NumberOfComponents", "1"))
        fmt = el.get("format", "ascii")
        what = f"DataArray {name!r}"
        if fmt == "ascii":
            values = parse_numbers(
                self.text(el), dtype.newbyteorder("="), path=self.path, what=what
            )
        elif fmt == "binary":
            blob = self._b64_payload(_no_spaces(self.text(el)), what)
            values = self._frombytes(blob, dtype, what)
        elif fmt == "appended":
            values = self._frombytes(self._appended_payload(el, what), dtype, what)
        else:
            raise self.fail(f"{what}: unknown format {fmt!r}")
        values = values.astype(dtype.newbyteorder("="), copy=False)
        if ncomp > 1:
            if values.size % ncomp:
                raise self.fail(
                    f"{what}: {values.size} values are not a multiple of {ncomp} components"
                )
            values = values.reshape(-1, ncomp)
        if n_tuples is not None and values.shape[0] != n_tuples:
            raise self.fail(f"{what}: expected {n_tuples} tuples, found {values.shape[0]}")
        return values

    def _frombytes(self, blob: bytes, dtype: np.dtype, what: str) -> np.ndarray:
        if len(blob) % dtype.itemsize:
            raise self.fail(
                f"{what}: {len(blob)} bytes are not a whole number of {dtype.itemsize}-byte values"
            )
        return np.frombuffer(blob, dtype)

    # inline base64: VTK encodes the block header and the data separately
    # (always when compressed); older writers encode them together. Both are read.
    def text(self, el: ET.Element) -> bytes:
        """The element's data: cut out of the file before parsing (see _cut_texts)."""
        slot = el.get(_SLOT)
        if slot is None:
            return (el.text or "").encode()
        start, end = self.slots[int(slot)]
        return self.source[start:end]

    def _b64_payload(self, text: bytes, what: str) -> bytes:
        hsize = self.header.itemsize
        try:
            if self.compressor:
                first = _b64(text[: 4 * hsize])
                nblocks = int(np.frombuffer(first, self.header, count=1)[0])
                hbytes = (3 + nblocks) * hsize
            else:
                hbytes = hsize
            hchars = -(-hbytes // 3) * 4
            if hbytes % 3 == 0 or text[hchars - 1 : hchars] == b"=":
                header = _b64(text[:hchars])
                body = _b64(text[hchars:])
            else:
                whole = _b64(text)
                header, body = whole[:hbytes], whole[hbytes:]
        except (binascii.Error, ValueError) as err:
            raise self.fail(f"{what}: bad base64 data ({err})") from None
        return self._unpack(header, body, what)

    def _appended_payload(self, el: ET.Element, what: str) -> bytes:
        if self.appended is None:
            raise self.fail(f"{what}: format='appended' but the file has no <AppendedData>")
        try:
            offset = int(el.get("offset", "0"))
        except ValueError:
            raise self.fail(f"{what}: bad offset {el.get('offset')!r}") from None
        hsize = self.header.itemsize
        if self.appended_enc == "base64":
            return self._appended_b64(offset, what)
        raw = self.appended
        if self.compressor:
            nblocks = int(self._header_values(raw[offset : offset + hsize], what)[0])
            hbytes = (3 + nblocks) * hsize
            header = raw[offset : offset + hbytes]
            sizes = self._header_values(header, what)
            body = raw[offset + hbytes : offset + hbytes + int(sizes[3:].sum())]
        else:
            header = raw[offset : offset + hsize]
            nbytes = int(self._header_values(header, what)[0])
            body = raw[offset + hsize : offset + hsize + nbytes]
        return self._unpack(header, body, what)

    def _appended_b64(self, offset: int, what: str) -> bytes:
        # appended base64: the header is encoded on its own or together with the
        # data (VTK does both); the data length follows from the header
        text = self.appended[offset:].lstrip()
        hsize = self.header.itemsize
        try:
            if self.compressor:
                first = _b64(text[: 4 * hsize])
                hbytes = (3 + int(np.frombuffer(first, self.header, count=1)[0])) * hsize
            else:
                hbytes = hsize
            hchars = -(-hbytes // 3) * 4
            header = _b64(text[:hchars])[:hbytes]
            sizes = self._header_values(header, what)
            nbytes = int(sizes[3:].sum()) if self.compressor else int(sizes[0])
            if hbytes % 3 == 0 or text[hchars - 1 : hchars] == b"=":
                body = _b64(text[hchars : hchars + -(-nbytes // 3) * 4])
            else:
                whole = _b64(text[: -(-(hbytes + nbytes) // 3) * 4])
                body = whole[hbytes : hbytes + nbytes]
        except (binascii.Error, ValueError) as err:
            raise self.fail(f"{what}: bad base64 data ({err})") from None
        return self._unpack(header, body, what)

    def _header_values(self, header: bytes, what: str) -> np.ndarray:
        if len(header) < self.header.itemsize or len(header) % self.header.itemsize:
            raise self.fail(f"{what}: truncated data header")
        return np.frombuffer(header, self.header)

    def _unpack(self, header: bytes, body: bytes, what: str) -> bytes:
        values = self._header_values(header, what)
        if not self.compressor:
            nbytes = int(values[0])
            if len(body) < nbytes:
                raise self.fail(f"{what}: truncated data ({len(body)} of {nbytes} bytes)")
            return body[:nbytes]
        if values.size < 3:
            raise self.fail(f"{what}: truncated compression header")
        nblocks, block_size, last_size = (int(v) for v in values[:3])
        csizes = values[3 : 3 + nblocks].astype(np.int64)
        if csizes.size != nblocks:
            raise self.fail(f"{what}: compression header lists {csizes.size} of {nblocks} blocks")
        if int(csizes.sum()) > len(body):
            raise self.fail(
                f"{what}: truncated compressed data ({len(body)} of {int(csizes.sum())} bytes)"
            )
        decompress = (
            zlib.decompress if self.compressor == "vtkZLibDataCompressor" else (lzma.decompress)
        )
        parts, pos = [], 0
        try:
            for c in csizes:
                parts.append(decompress(body[pos : pos + int(c)]))
                pos += int(c)
        except (zlib.error, lzma.LZMAError) as err:
            raise self.fail(f"{what}: bad compressed data ({err})") from None
        blob = b"".join(parts)
        expected = 0 if nblocks == 0 else (nblocks - 1) * block_size + (last_size or block_size)
        if len(blob) != expected:
            raise self.fail(f"{what}: decompressed {len(blob)} bytes, header says {expected}")
        return blob


def _no_spaces(text: bytes) -> bytes:
    text = text.strip()
    if any(text.find(c) >= 0 for c in (b" ", b"\n", b"\r", b"\t")):  # memchr: cheap
        text = text.translate(None, b" \t\r\n")
    return text


def _b64(text: bytes) -> bytes:
    # strict C decoding: as fast as it gets, and rejects anything that is not base64
    return binascii.a2b_base64(text, strict_mode=True)


_SLOT = "granxr_slot"
_DATA_ARRAY = re.compile(rb"<DataArray\b[^>]*>")


def _cut_texts(xml: bytes) -> tuple[bytes, list[tuple[int, int]]]:
    """Replace each DataArray's text by a slot number before parsing.

    The XML parser would otherwise copy megabytes of numbers or base64 into
    Python strings; the data is read straight from the file bytes instead.
    """
    parts, slots, pos = [], [], 0
    for m in _DATA_ARRAY.finditer(xml):
        tag = m.group(0)
        if tag.endswith(b"/>"):
            continue
        end = xml.find(b"<", m.end())
        if end < 0:
            break  # malformed: the parser will say so
        parts.append(xml[pos : m.start()])
        parts.append(tag[:-1] + b' %s="%d">' % (_SLOT.encode(), len(slots)))
        slots.append((m.end(), end))
        pos = end
    parts.append(xml[pos:])
    return b"".join(parts), slots


def _split_appended(raw: bytes, path: str) -> tuple[bytes, tuple[int, int] | None, str]:
    """XML without the appended payload, the payload's span in ``raw``, its encoding."""
    start = raw.find(b"<AppendedData")
    if start < 0:
        return raw, None, ""
    tag_end = raw.find(b">", start)
    if tag_end < 0:
        raise VTKFormatError("truncated <AppendedData> element", path=path)
    tag = raw[start : tag_end + 1].decode("latin-1")
    encoding = "base64" if 'encoding="base64"' in tag else "raw"
    underscore = raw.find(b"_", tag_end)
    if underscore < 0:
        raise VTKFormatError("<AppendedData> without the '_' marker", path=path)
    end = raw.rfind(b"</AppendedData>")
    if end < underscore:
        raise VTKFormatError("truncated appended data (no </AppendedData>)", path=path)
    rest = raw[end + len(b"</AppendedData>") :]
    return raw[:start] + b"<AppendedData/>" + rest, (underscore + 1, end), encoding


def read_xml(
    path: str,
    raw: bytes,
    *,
    read_blocks: bool = True,
    arrays=None,
    geometry: bool | str = True,
    read_child,
) -> VTKData:
    """Parse the bytes of an XML VTK file; see :func:`granxr.io.vtk.read_vtk`.

    ``read_child(path, arrays=..., geometry=...)`` reads the files a ``.vtm``, ``.pvd`` or
    parallel master refers to (legacy or XML): the generic reader passes itself.
    """
    opts = {"arrays": arrays, "geometry": geometry, "read_child": read_child}
    key = file_key(path)
    parsed = _TREES.get(key)
    if parsed is None:
        xml_bytes, span, encoding = _split_appended(raw, path)
        cut, slots = _cut_texts(xml_bytes)
        try:
            root = ET.fromstring(cut)
        except ET.ParseError as err:
            raise VTKFormatError(f"malformed XML ({err})", path=path) from None
        parsed = (span, encoding, slots, root)
        # keep the structure (tags and data offsets, no data): the next array of this
        # file skips the XML parse. Inline data comes before any <AppendedData>, so the
        # offsets hold in the raw bytes too.
        _TREES.put(key, parsed, 2 * len(cut) + 64 * len(slots))
    span, encoding, slots, root = parsed
    appended = None if span is None else raw[span[0] : span[1]]
    if root.tag != "VTKFile":
        raise VTKFormatError(f"root element is <{root.tag}>, not <VTKFile>", path=path)
    ftype = root.get("type", "")
    version = "xml " + root.get("version", "")
    folder = os.path.dirname(path)
    if ftype in _SERIAL:
        dec = _Decoder(path, root, appended, encoding)
        dec.source, dec.slots = raw, slots
        dec.arrays, dec.geometry = arrays, geometry
        grid = root.find(ftype)
        if grid is None:
            raise VTKFormatError(f"no <{ftype}> element", path=path)
        pieces = [_read_piece(dec, ftype, piece) for piece in grid.findall("Piece")]
        if ftype == "RectilinearGrid" and len(pieces) > 1:
            return _as_multiblock(path, pieces, version)
        out = (
            concat_pieces(path, _SERIAL[ftype], pieces)
            if pieces
            else VTKData(kind=_SERIAL[ftype], path=path)
        )
        out.field_data = _field_data(dec, grid)
        out.version = version
        return out
    if ftype in _PARALLEL:
        return _read_parallel(path, root, ftype, folder, version, opts)
    if ftype == "vtkMultiBlockDataSet":
        top = root.find("vtkMultiBlockDataSet")
        if top is None:
            raise VTKFormatError("no <vtkMultiBlockDataSet> element", path=path)
        return VTKData(
            kind="multiblock",
            path=path,
            version=version,
            blocks=_read_blocks(path, top, folder, read_blocks, opts),
        )
    if ftype == "Collection":
        coll = root.find("Collection")
        if coll is None:
            raise VTKFormatError("no <Collection> element", path=path)
        blocks = []
        for k, ds in enumerate(coll.findall("DataSet")):
            file = ds.get("file")
            target = os.path.join(folder, file) if file else None
            data = _read_child(path, target, opts) if (read_blocks and target) else None
            blocks.append(
                VTKBlock(name=file or "", index=k, path=target, data=data, attrs=dict(ds.attrib))
            )
        return VTKData(kind="collection", path=path, version=version, blocks=blocks)
    raise VTKFormatError(f"unknown or unsupported VTK XML type {ftype!r}", path=path)


def _read_child(master: str, target: str, opts: dict) -> VTKData:
    if not os.path.exists(target):
        raise VTKFormatError(f"referenced file {target} does not exist", path=master)
    return _child_reader(opts)(target, **_child_opts(opts))


def _child_reader(opts: dict):
    return opts["read_child"]


def _child_opts(opts: dict) -> dict:
    return {k: v for k, v in opts.items() if k != "read_child"}


def _read_blocks(
    path: str, parent: ET.Element, folder: str, read: bool, opts: dict
) -> list[VTKBlock]:
    blocks = []
    for k, child in enumerate(parent):
        index = int(child.get("index", k))
        name = child.get("name", "")
        if child.tag == "Block":  # nested multiblock
            sub = VTKData(
                kind="multiblock", path=path, blocks=_read_blocks(path, child, folder, read, opts)
            )
            blocks.append(VTKBlock(name=name, index=index, data=sub, attrs=dict(child.attrib)))
        elif child.tag in ("DataSet", "Piece"):
            file = child.get("file")
            target = os.path.join(folder, file) if file else None
            data = _read_child(path, target, opts) if (read and target) else None
            blocks.append(
                VTKBlock(name=name, index=index, path=target, data=data, attrs=dict(child.attrib))
            )
    return blocks


def _read_parallel(
    path: str, root: ET.Element, ftype: str, folder: str, version: str, opts: dict
) -> VTKData:
    grid = root.find(ftype)
    if grid is None:
        raise VTKFormatError(f"no <{ftype}> element", path=path)
    serial = _PARALLEL[ftype]
    pieces = []
    for piece in grid.findall("Piece"):
        source = piece.get("Source")
        if not source:
            raise VTKFormatError("<Piece> without Source", path=path)
        target = os.path.join(folder, source)
        if not os.path.exists(target):
            warn_missing_piece(path, target)
            continue
        pieces.append(_child_reader(opts)(target, **_child_opts(opts)))
    if serial == "RectilinearGrid" and len(pieces) > 1:
        return _as_multiblock(path, pieces, version)
    if not pieces:  # every rank was empty: arrays as declared, with no values
        out = VTKData(kind=_SERIAL[serial], path=path, version=version)
        for section, dest in (("PPointData", out.point_data), ("PCellData", out.cell_data)):
            el = grid.find(section)
            for arr in [] if el is None else el.findall("PDataArray"):
                dtype = np.dtype(_TYPES.get(arr.get("type", "Float64"), "f8"))
                ncomp = int(arr.get("NumberOfComponents", "1"))
                dest[arr.get("Name", "")] = np.zeros((0, ncomp) if ncomp > 1 else 0, dtype)
        pts = grid.find("PPoints/PDataArray")
        if pts is not None:
            out.points = np.zeros((0, 3), np.dtype(_TYPES.get(pts.get("type", "Float32"), "f4")))
        return out
    out = concat_pieces(path, _SERIAL[serial], pieces)
    out.version = version
    return out


def _as_multiblock(path: str, pieces: list[VTKData], version: str) -> VTKData:
    blocks = [
        VTKBlock(name=f"piece{k}", index=k, path=p.path, data=p) for k, p in enumerate(pieces)
    ]
    return VTKData(kind="multiblock", path=path, version=version, blocks=blocks)


def _field_data(dec: _Decoder, grid: ET.Element) -> dict[str, np.ndarray]:
    fd = grid.find("FieldData")
    out = {}
    if fd is not None:
        for arr in fd.findall("DataArray"):
            if arr.get("type") == "String":
                continue
            out[arr.get("Name", "")] = dec.array(arr)
    return out


def _arrays(dec: _Decoder, el: ET.Element | None, n: int) -> dict[str, np.ndarray]:
    out = {}
    if el is None:
        return out
    for arr in el.findall("DataArray"):
        name = arr.get("Name", "")
        if arr.get("type") == "String" or (dec.arrays is not None and name not in dec.arrays):
            continue
        out[name] = dec.array(arr, n)
    return out


def _cells(dec: _Decoder, el: ET.Element | None, n_cells: int, what: str):
    if el is None or n_cells == 0:
        return np.zeros(1, np.int64), np.zeros(0, np.int64)
    named = {a.get("Name"): a for a in el.findall("DataArray")}
    if "connectivity" not in named or "offsets" not in named:
        raise dec.fail(f"<{what}> needs 'connectivity' and 'offsets' arrays")
    conn = dec.array(named["connectivity"]).astype(np.int64, copy=False).ravel()
    ends = dec.array(named["offsets"]).astype(np.int64, copy=False).ravel()
    if ends.size != n_cells:
        raise dec.fail(f"<{what}>: {ends.size} offsets for {n_cells} cells")
    if np.any(np.diff(ends) < 0) or (ends.size and (ends[0] < 0 or ends[-1] != conn.size)):
        raise dec.fail(f"<{what}>: offsets do not describe {conn.size} connectivity entries")
    return np.concatenate([[0], ends]), conn


def _int_attr(dec: _Decoder, el: ET.Element, name: str) -> int:
    try:
        return int(el.get(name, "0"))
    except ValueError:
        raise dec.fail(f"<Piece> has a bad {name}={el.get(name)!r}") from None


def _read_piece(dec: _Decoder, ftype: str, piece: ET.Element) -> VTKData:
    out = VTKData(kind=_SERIAL[ftype], path=dec.path)
    if ftype == "RectilinearGrid":
        try:
            extent = [int(v) for v in piece.get("Extent", "").split()]
        except ValueError:
            extent = []
        if len(extent) != 6:
            raise dec.fail("<Piece> of a RectilinearGrid needs an Extent of 6 integers")
        dims = tuple(extent[2 * i + 1] - extent[2 * i] + 1 for i in range(3))
        arrays = piece.findall("Coordinates/DataArray")
        if len(arrays) != 3:
            raise dec.fail(f"<Coordinates> needs 3 DataArrays, found {len(arrays)}")
        coords = tuple(
            dec.array(a, dims[i]).astype(np.float64).ravel() for i, a in enumerate(arrays)
        )
        out.coordinates, out.dimensions = coords, dims
        gx, gy, gz = np.meshgrid(*coords, indexing="ij")
        out.points = np.stack([g.ravel(order="F") for g in (gx, gy, gz)], axis=1)
        n_points = out.n_points
        n_cells = int(np.prod([max(d - 1, 1) for d in dims]))
        out.point_data = _arrays(dec, piece.find("PointData"), n_points)
        out.cell_data = _arrays(dec, piece.find("CellData"), n_cells)
        return out
    n_points = _int_attr(dec, piece, "NumberOfPoints")
    pts = piece.find("Points/DataArray")
    if not dec.geometry and ftype != "StructuredGrid":
        # only the data arrays were asked for: stand-in points with the right shape, no cells
        dtype = np.dtype(_TYPES.get(pts.get("type", "Float32"), "f4") if pts is not None else "f4")
        out.points = np.broadcast_to(np.array(np.nan, dtype), (n_points, 3))
        tags = (
            ("NumberOfCells",)
            if ftype == "UnstructuredGrid"
            else tuple("NumberOf" + t for t, _, _ in _POLY_SETS)
        )
        n_cells = sum(_int_attr(dec, piece, t) for t in tags)
        out.point_data = _arrays(dec, piece.find("PointData"), n_points)
        out.cell_data = _arrays(dec, piece.find("CellData"), n_cells)
        return out
    if pts is not None:
        points = dec.array(pts)
        if points.ndim == 1:
            points = points.reshape(-1, 3)
        if points.shape != (n_points, 3):
            raise dec.fail(f"Points: expected {n_points} x 3 values, found {points.shape}")
        out.points = points
    elif n_points:
        raise dec.fail(f"<Piece> declares {n_points} points but has no <Points>")
    if dec.geometry == "points" and ftype != "StructuredGrid":  # points only, no cells
        tags = (
            ("NumberOfCells",)
            if ftype == "UnstructuredGrid"
            else tuple("NumberOf" + t for t, _, _ in _POLY_SETS)
        )
        n_cells = sum(_int_attr(dec, piece, t) for t in tags)
        out.point_data = _arrays(dec, piece.find("PointData"), n_points)
        out.cell_data = _arrays(dec, piece.find("CellData"), n_cells)
        return out
    if ftype == "UnstructuredGrid":
        n_cells = _int_attr(dec, piece, "NumberOfCells")
        cells = piece.find("Cells")
        out.offsets, out.connectivity = _cells(dec, cells, n_cells, "Cells")
        if n_cells:
            types = [a for a in cells.findall("DataArray") if a.get("Name") == "types"]
            if not types:
                raise dec.fail("<Cells> needs a 'types' array")
            out.cell_types = dec.array(types[0], n_cells).astype(np.uint8)
    elif ftype == "PolyData":
        offs, conns, kinds = [np.zeros(1, np.int64)], [], []
        n_conn = 0
        for tag, single, poly in _POLY_SETS:
            count = _int_attr(dec, piece, "NumberOf" + tag)
            offsets, conn = _cells(dec, piece.find(tag), count, tag)
            sizes = np.diff(offsets)
            if tag == "Polys":
                kind = np.select([sizes == 3, sizes == 4], [VTK_TRIANGLE, VTK_QUAD], VTK_POLYGON)
            else:
                kind = np.where(sizes == (1 if tag == "Verts" else 2), single, poly)
            offs.append(offsets[1:] + n_conn)
            conns.append(conn)
            kinds.append(kind.astype(np.uint8))
            n_conn += conn.size
        out.offsets = np.concatenate(offs)
        out.connectivity = np.concatenate(conns)
        out.cell_types = np.concatenate(kinds)
        n_cells = out.n_cells
    else:  # StructuredGrid
        try:
            extent = [int(v) for v in piece.get("Extent", "").split()]
            out.dimensions = tuple(extent[2 * i + 1] - extent[2 * i] + 1 for i in range(3))
        except (ValueError, IndexError):
            raise dec.fail("<Piece> of a StructuredGrid needs an Extent of 6 integers") from None
        n_points = out.n_points
        n_cells = int(np.prod([max(d - 1, 1) for d in out.dimensions]))
    if out.connectivity.size and (
        out.connectivity.min() < 0 or out.connectivity.max() >= out.n_points
    ):
        raise dec.fail(f"cell connectivity refers to points outside 0..{out.n_points - 1}")
    out.point_data = _arrays(dec, piece.find("PointData"), n_points)
    out.cell_data = _arrays(dec, piece.find("CellData"), n_cells)
    return out
