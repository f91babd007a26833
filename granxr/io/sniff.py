"""What a file is, from its content (never its extension), and which opener reads it.

:func:`sniff` is the one content sniffer of granxr: every opener
(:func:`granxr.open_trajectory`, :func:`granxr.open_mesh`,
:func:`granxr.open_contacts`, the ``liggghts`` xarray engine, ``granxr info``)
asks it what a file is, and :func:`check_opener` turns a file given to the
wrong opener into a clear error that names the file, what it is and the
opener that reads it.

Kinds (``FileKind.kind``):

============================  =====================================================
``dump``                      text ``dump custom``/``atom`` (``ITEM: ATOMS``), also ``.gz``/``.bz2``
``dump-local``                text ``dump local`` (``ITEM: ENTRIES``): contacts, clump bodies
``dump-bin``                  binary ``.bin`` dump (old LAMMPS layout, no magic string)
``vtk-particles``             particle VTK (legacy POLYDATA with VERTICES, XML with vertex cells,
                              ``dump atom/vtk``), also an empty frame (``POINTS 0``)
``vtk-mesh``                  triangle mesh VTK (POLYGONS, or triangle cells), hexahedral grid
``vtk-contacts``              ``dump local/gran/vtk`` (LINES: one line per contact)
``vtk-box``                   a ``boundingBox`` companion (2x2x2 rectilinear grid, one hexahedron)
``vtk-decomposition``         ``dump decomposition/vtk`` (rectilinear grid of processor cuts)
``vtm``, ``pvd``              multiblock / collection (particles, meshes, contacts)
``stl``                       ASCII or binary STL
``h5md``                      H5MD (HDF5)
``netcdf-cf``                 CF NetCDF (as written by granxr)
``netcdf-amber``              AMBER NetCDF trajectory
``netcdf``, ``hdf5``          other NetCDF / HDF5
``log``                       ``log.liggghts`` / ``log.lammps``
``unknown``                   anything else
============================  =====================================================

Examples
--------
>>> import os, tempfile, pathlib
>>> p = os.path.join(tempfile.mkdtemp(), "any.name")
>>> _ = pathlib.Path(p).write_text("ITEM: TIMESTEP\\n0\\nITEM: NUMBER OF ATOMS\\n0\\n")
>>> k = sniff(p)
>>> k.kind, k.openers
('dump', ('granxr.open_trajectory',))
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass

from granxr.errors import FormatError

__all__ = ["FileKind", "sniff", "is_log", "check_opener", "TRAJECTORY", "MESH", "CONTACTS"]

TRAJECTORY = "granxr.open_trajectory"
MESH = "granxr.open_mesh"
CONTACTS = "granxr.open_contacts"
LOG = "granxr.read_log"

_HEAD = 4096
_LOG_STARTS = (b"LIGGGHTS (Version", b"LAMMPS (")  # a log's first line (sniff and is_log)
_LEADING_BLANKS = b"\xef\xbb\xbf \t\r\n"  # a BOM and blanks before a file's first word
_OPENERS = {
    "dump": (TRAJECTORY,),
    "dump-bin": (TRAJECTORY,),
    "dump-local": (CONTACTS,),
    "vtk-particles": (TRAJECTORY,),
    "vtk-mesh": (MESH,),
    "vtk-contacts": (CONTACTS,),
    "vtk-box": (),
    "vtk-decomposition": (),
    "vtm": (TRAJECTORY, MESH, CONTACTS),
    "pvd": (TRAJECTORY, MESH, CONTACTS),
    "stl": (MESH,),
    "h5md": (TRAJECTORY,),
    "netcdf-cf": (TRAJECTORY,),
    "netcdf-amber": (),
    "netcdf": (),
    "hdf5": (),
    "log": (LOG,),
    "unknown": (),
}
_WHAT = {
    "dump": "a LIGGGHTS text dump (ITEM: ATOMS)",
    "dump-bin": "a LIGGGHTS binary (.bin) dump",
    "dump-local": "a LIGGGHTS 'dump local' file (ITEM: ENTRIES: contacts or clump bodies)",
    "vtk-particles": "a particle VTK file (dump custom/vtk or atom/vtk)",
    "vtk-mesh": "a mesh VTK file (dump mesh/vtk triangles, or a grid of hexahedra)",
    "vtk-contacts": "a contact VTK file (dump local/gran/vtk: one line per contact)",
    "vtk-box": "a VTK boundingBox file (the simulation box of one particle frame; "
    "granxr reads it as box_lo/box_hi beside the particle file of the same step)",
    "vtk-decomposition": "a 'dump decomposition/vtk' file (the processor cuts, no particles "
    "and no mesh; granxr has no reader for it)",
    "vtm": "a VTK multiblock (.vtm)",
    "pvd": "a ParaView collection (.pvd)",
    "stl": "an STL mesh",
    "h5md": "an H5MD file",
    "netcdf-cf": "a CF NetCDF file",
    "netcdf-amber": "an AMBER NetCDF trajectory (read it with MDAnalysis, OVITO or VMD; "
    "granxr writes this convention but reads only its own CF NetCDF and H5MD)",
    "netcdf": "a NetCDF file that is not a granxr CF trajectory",
    "hdf5": "an HDF5 file that is neither H5MD nor NetCDF-4",
    "log": "a LIGGGHTS log",
    "unknown": "not a format granxr reads",
}


@dataclass(frozen=True)
class FileKind:
    """What :func:`sniff` found.

    Attributes
    ----------
    kind : str
        One of the kinds in the module docstring.
    flavour : str
        Detail of the encoding: ``"legacy"``/``"xml"`` (VTK), ``"ascii"``/``"binary"``
        (STL), ``"gz"``/``"bz2"`` (compressed dumps), else ``""``.
    openers : tuple of str
        The public functions that read it (empty: none in granxr).

    Examples
    --------
    >>> FileKind("stl", "ascii").what
    'an STL mesh'
    """

    kind: str
    flavour: str = ""

    @property
    def openers(self) -> tuple[str, ...]:
        """Public functions that read this kind."""
        return _OPENERS[self.kind]

    @property
    def what(self) -> str:
        """A short description for messages."""
        return _WHAT[self.kind]


def is_log(path: str | os.PathLike) -> bool:
    """Whether a file starts with a LIGGGHTS or LAMMPS log's banner line, as :func:`sniff`'s
    ``"log"`` kind does, reading less.

    One open and a 256-byte read, where :func:`sniff` reads 4 KiB and tests every format
    (and opens the file again to test for a binary dump): the run's log is looked for
    among the files beside every dump that is opened.

    Examples
    --------
    >>> import os, tempfile
    >>> p = os.path.join(tempfile.mkdtemp(), "run.txt")
    >>> with open(p, "w") as f:
    ...     _ = f.write("LIGGGHTS (Version LIGGGHTS-PUBLIC 3.8.0)\\nunits si\\n")
    >>> is_log(p), sniff(p).kind
    (True, 'log')
    """
    try:
        with open(path, "rb") as fh:
            head = fh.read(256)
    except (OSError, TypeError):
        return False
    return head.lstrip(_LEADING_BLANKS).startswith(_LOG_STARTS)


def sniff(path: str | os.PathLike) -> FileKind:
    """Say what a file is from its content, and which granxr opener reads it.

    Parameters
    ----------
    path : str or path-like
        Any file.

    Returns
    -------
    FileKind
        ``kind == "unknown"`` for a file granxr does not read (or cannot open).

    Examples
    --------
    >>> import os, tempfile
    >>> folder = tempfile.mkdtemp()
    >>> p = os.path.join(folder, "plate.dat")
    >>> with open(p, "w") as f:
    ...     _ = f.write("solid s\\nfacet normal 0 0 1\\nouter loop\\nvertex 0 0 0\\n"
    ...                 "vertex 1 0 0\\nvertex 0 1 0\\nendloop\\nendfacet\\nendsolid s\\n")
    >>> sniff(p).kind, sniff(p).flavour, sniff(p).openers
    ('stl', 'ascii', ('granxr.open_mesh',))
    >>> q = os.path.join(folder, "box.vtk")
    >>> with open(q, "w") as f:
    ...     _ = f.write("# vtk DataFile Version 5.1\\nGenerated by LIGGGHTS\\nASCII\\n"
    ...                 "DATASET RECTILINEAR_GRID\\nDIMENSIONS 2 2 2\\n")
    >>> sniff(q).kind
    'vtk-box'
    """
    try:
        with open(path, "rb") as fh:
            head = fh.read(_HEAD)
            size = os.fstat(fh.fileno()).st_size
    except (OSError, TypeError):
        return FileKind("unknown")
    path = os.fspath(path)
    if head[:2] == b"\x1f\x8b" or head[:3] == b"BZh":
        return _compressed(path, head)
    text = head.lstrip(_LEADING_BLANKS)
    if text.startswith(b"ITEM:"):
        return FileKind(_dump_kind(head))
    if text.startswith((b"# vtk DataFile", b"# vtk datafile")):
        return _legacy_vtk(path, head)
    if text.startswith(b"<") and b"<VTKFile" in head:
        return _xml_vtk(path, head)
    if head.startswith(b"\x89HDF\r\n\x1a\n"):
        return _hdf5(path)
    if head[:3] == b"CDF" and head[3:4] in (b"\x01", b"\x02", b"\x05"):
        return _classic_netcdf(path)
    if text.startswith(b"solid") and (b"facet" in head or b"endsolid" in head):
        return FileKind("stl", "ascii")
    if size >= 84 and len(head) >= 84:
        n = int.from_bytes(head[80:84], "little")
        if size == 84 + 50 * n:
            return FileKind("stl", "binary")
    if text.startswith(_LOG_STARTS):
        return FileKind("log")
    from granxr.io.dump.binary import looks_binary

    if looks_binary(path):
        return FileKind("dump-bin")
    return FileKind("unknown")


def check_opener(path: str | os.PathLike, opener: str, kind: FileKind | None = None) -> FileKind:
    """Raise a clear error when ``opener`` does not read ``path``; else return its kind.

    A file of no known kind passes: the opener's parser then says what is wrong
    with it (file, frame and line), which is more use than "unknown".

    Parameters
    ----------
    path : str or path-like
        The file.
    opener : str
        :data:`TRAJECTORY`, :data:`MESH` or :data:`CONTACTS`.
    kind : FileKind, optional
        The kind if already sniffed.

    Returns
    -------
    FileKind

    Raises
    ------
    granxr.errors.FormatError
        The file is something else; the message says what and which opener reads it.

    Examples
    --------
    >>> import os, tempfile, pathlib
    >>> p = os.path.join(tempfile.mkdtemp(), "dump.x")
    >>> _ = pathlib.Path(p).write_text("ITEM: TIMESTEP\\n0\\nITEM: NUMBER OF ATOMS\\n0\\n")
    >>> try:
    ...     check_opener(p, MESH)
    ... except FormatError as err:
    ...     reason = str(err).split(": ", 1)[1]
    >>> what, fix = reason.split("; ")
    >>> what
    'granxr.open_mesh cannot read it: it is a LIGGGHTS text dump (ITEM: ATOMS)'
    >>> fix
    'read it with granxr.open_trajectory'
    """
    kind = kind or sniff(path)
    if opener in kind.openers or kind.kind == "unknown":
        # unknown content goes to the opener's parser, whose error says what is wrong and where
        return kind
    if kind.openers:
        hint = "read it with " + " or ".join(kind.openers)
    else:
        hint = "no granxr opener reads it"
    raise FormatError(f"{opener} cannot read it: it is {kind.what}; {hint}", path=os.fspath(path))


def _dump_kind(head: bytes) -> str:
    if b"ITEM: NUMBER OF ENTRIES" in head or b"ITEM: ENTRIES" in head:
        return "dump-local"
    if b"ITEM: NUMBER OF ATOMS" in head or b"ITEM: ATOMS" in head:
        return "dump"
    return "unknown"  # a dump cut before it says which: its reader reports where


def _compressed(path: str, head: bytes) -> FileKind:
    import bz2
    import gzip
    import zlib

    flavour = "gz" if head[:2] == b"\x1f\x8b" else "bz2"
    opener = gzip.open if flavour == "gz" else bz2.open
    try:
        with opener(path, "rb") as fh:
            inner = fh.read(_HEAD)
    except (OSError, EOFError, ValueError, zlib.error):
        # a corrupt archive: the dump reader reports it with the file name
        return FileKind("dump", flavour)
    if inner.lstrip().startswith(b"ITEM:"):
        return FileKind(_dump_kind(inner), flavour)
    return FileKind("unknown", flavour)


_LEGACY_CELLS = re.compile(
    rb"^[ \t]*(VERTICES|POLYGONS|LINES|TRIANGLE_STRIPS|POINT_DATA|CELL_DATA)\b", re.M
)
_SIZES = {
    "float": 4,
    "double": 8,
    "int": 4,
    "unsigned_int": 4,
    "long": 8,
    "unsigned_long": 8,
    "short": 2,
    "unsigned_short": 2,
    "char": 1,
    "unsigned_char": 1,
    "vtktypeint64": 8,
    "vtktypeuint64": 8,
    "bit": 1,
}


def _legacy_vtk(path: str, head: bytes) -> FileKind:
    lines = head.split(b"\n", 5)
    if len(lines) < 5:
        return FileKind("unknown", "legacy")
    version, title = lines[0].decode("latin-1"), lines[1].decode("latin-1")
    binary = lines[2].strip().upper() == b"BINARY"
    dataset = lines[3].split()
    kind = dataset[1].upper() if len(dataset) >= 2 else b""
    if kind == b"RECTILINEAR_GRID":
        dims = lines[4].split()[1:4] if lines[4].upper().startswith(b"DIMENSIONS") else []
        if ("Version 2.0" in version and "mesh/gran/VTK export" in title) or (
            dims and dims != [b"2", b"2", b"2"]
        ):
            return FileKind("vtk-decomposition", "legacy")
        return FileKind("vtk-box", "legacy")
    if kind == b"POLYDATA":
        return FileKind(_polydata_kind(path, binary), "legacy")
    if kind == b"UNSTRUCTURED_GRID":
        return FileKind(_from_data(path), "legacy")
    return FileKind("unknown", "legacy")


def _polydata_kind(path: str, binary: bool) -> str:
    """Particles (VERTICES), mesh (POLYGONS) or contacts (LINES) of a legacy POLYDATA."""
    with open(path, "rb") as fh:
        raw = fh.read()
    m = re.search(rb"^[ \t]*POINTS[ \t]+(\d+)[ \t]+(\w+)[^\n]*\n", raw, re.M)
    if m is None:
        return "unknown"
    n = int(m.group(1))
    if n == 0:
        return "vtk-particles"  # an empty particle frame (header and POINTS 0)
    start = m.end()
    if binary:
        start += n * 3 * _SIZES.get(m.group(2).decode().lower(), 4)
    cells = _LEGACY_CELLS.search(raw, start)
    if cells is None:
        return "vtk-particles"
    return {
        b"VERTICES": "vtk-particles",
        b"POLYGONS": "vtk-mesh",
        b"TRIANGLE_STRIPS": "vtk-mesh",
        b"LINES": "vtk-contacts",
    }.get(cells.group(1), "vtk-particles")


def _from_data(path: str) -> str:
    """Kind of an unstructured grid from its cells and arrays (one read of the geometry)."""
    from granxr.errors import VTKFormatError
    from granxr.io.vtk.generic import read_vtk
    from granxr.io.vtk.model import VTK_HEXAHEDRON, VTK_TRIANGLE

    try:
        data = read_vtk(path, arrays={"id"})
    except VTKFormatError:
        return "unknown"
    types = set(data.cell_types.tolist())
    if data.n_points == 0 or "id" in data.point_data or types <= {1, 2}:
        return "vtk-particles"  # VTK_VERTEX / VTK_POLY_VERTEX cells, or an empty frame
    if types == {VTK_HEXAHEDRON} and data.n_cells == 1:
        return "vtk-box"
    if types == {VTK_HEXAHEDRON}:
        return "vtk-mesh"  # a grid of hexahedra (a CFD-DEM fluid mesh)
    if VTK_TRIANGLE in types:
        return "vtk-mesh"
    if types == {3}:
        return "vtk-contacts"
    return "unknown"


_XML_TYPE = re.compile(rb'<VTKFile[^>]*\btype="(\w+)"')
_COUNTS = re.compile(rb'Number(Of(?:Verts|Polys|Lines|Strips|Points))="(\d+)"')


def _xml_vtk(path: str, head: bytes) -> FileKind:
    m = _XML_TYPE.search(head)
    kind = m.group(1).decode() if m else ""
    if kind == "vtkMultiBlockDataSet":
        return FileKind("vtm", "xml")
    if kind == "Collection":
        return FileKind("pvd", "xml")
    if kind in ("RectilinearGrid", "PRectilinearGrid"):
        return FileKind("vtk-box", "xml")
    if kind == "PolyData":
        counts = {k.decode(): int(v) for k, v in _COUNTS.findall(head)}
        if counts.get("OfPolys", 0) or counts.get("OfStrips", 0):
            return FileKind("vtk-mesh", "xml")
        if counts.get("OfLines", 0):
            return FileKind("vtk-contacts", "xml")
        if counts.get("OfVerts", 0) or counts.get("OfPoints", 0) == 0:
            return FileKind("vtk-particles", "xml")
        return FileKind(_from_data(path), "xml")
    if kind in ("PPolyData", "PUnstructuredGrid"):
        point = re.search(rb"<PPointData.*?</PPointData>", head, re.S)
        if point is not None and b'Name="id"' in point.group(0):
            return FileKind("vtk-particles", "xml")
        if b'Name="id1"' in head:
            return FileKind("vtk-contacts", "xml")
        return FileKind("vtk-mesh" if kind == "PPolyData" else "vtk-particles", "xml")
    if kind == "UnstructuredGrid":
        return FileKind(_from_data(path), "xml")
    return FileKind("unknown", "xml")


def _hdf5(path: str) -> FileKind:
    import h5py

    try:
        with h5py.File(path, "r") as fh:
            if "h5md" in fh:
                return FileKind("h5md")
            conventions = _text(fh.attrs.get("Conventions"))
            netcdf = "_NCProperties" in fh.attrs or conventions is not None
    except OSError:
        return FileKind("unknown")
    if not netcdf:
        return FileKind("hdf5")
    return FileKind(_netcdf_kind(conventions))


def _classic_netcdf(path: str) -> FileKind:
    try:
        import netCDF4

        with netCDF4.Dataset(path) as nc:
            conventions = getattr(nc, "Conventions", None)
    except (OSError, ImportError):
        return FileKind("unknown")
    return FileKind(_netcdf_kind(_text(conventions)))


def _text(value) -> str | None:
    if value is None:
        return None
    if isinstance(value, bytes):
        return value.decode("latin-1")
    return str(value)


def _netcdf_kind(conventions: str | None) -> str:
    if conventions and "AMBER" in conventions.upper():
        return "netcdf-amber"
    if conventions and conventions.upper().startswith("CF"):
        return "netcdf-cf"
    return "netcdf"
