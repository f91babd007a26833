"""The generic VTK reader and writer: legacy or XML, found from the content.

:func:`read_vtk` reads any VTK file LIGGGHTS writes into one
:class:`~granxr.io.vtk.model.VTKData` (formats and the data model: :mod:`granxr.io.vtk.model`);
:func:`write_vtk` writes one. Both
are re-exported as ``granxr.io.vtk.read_vtk`` / ``granxr.io.vtk.write_vtk``. The XML reader
reads the children of ``.vtm``/``.pvd``/``.pvtu`` files through the :func:`read_vtk` it is
given, so it does not import this module back.

Examples
--------
>>> import os, tempfile
>>> p = os.path.join(tempfile.mkdtemp(), "empty.vtk")
>>> with open(p, "w") as f:
...     _ = f.write("# vtk DataFile Version 5.1\\nempty\\nASCII\\n"
...                 "DATASET POLYDATA\\nPOINTS 0 float\\n")
>>> read_vtk(p).n_points
0
"""

from __future__ import annotations

import os
from collections.abc import Collection
from pathlib import Path

from granxr._atomic import atomic_path
from granxr.errors import VTKFormatError
from granxr.io.vtk.legacy import read_legacy, write_legacy
from granxr.io.vtk.model import VTKData, _sniff_bytes
from granxr.io.vtk.xml import read_xml
from granxr.io.vtk.xml_write import write_xml

__all__ = ["read_vtk", "write_vtk"]


def read_vtk(
    path: str | os.PathLike,
    *,
    blocks: bool = True,
    arrays: Collection[str] | None = None,
    geometry: bool | str = True,
) -> VTKData:
    """Read one legacy or XML VTK file (format found from its content).

    Parameters
    ----------
    path : str or path-like
        The file (``.vtk``, ``.vtu``, ``.vtp``, ``.vtr``, ``.pvtu``, ``.pvtp``,
        ``.pvtr``, ``.vtm``, ``.pvd``, whatever its extension).
    blocks : bool
        For ``.vtm``/``.pvd``: read the referenced files (default). With
        ``False`` only the block list (names, indices, paths, attrs) is built,
        which is how series readers stay lazy.
    arrays : collection of str, optional
        Decode only these point/cell data arrays (others are skipped without
        being parsed and are absent from the result). Default: all.
    geometry : bool or "points"
        With ``False``, points and cells are not decoded: ``points`` is a
        read-only NaN stand-in of the right shape and dtype (so ``n_points``
        holds) and there are no cells; ``"points"`` decodes the points but not
        the cells. Rectilinear coordinates are always read.
        Together with ``arrays`` this reads one column of a big file cheaply.

    Returns
    -------
    VTKData

    Raises
    ------
    granxr.errors.VTKFormatError
        Malformed or unsupported content; the message names the file.
    FileNotFoundError
        The file does not exist.

    Examples
    --------
    >>> import os, tempfile
    >>> p = os.path.join(tempfile.mkdtemp(), "box.vtr")
    >>> with open(p, "w") as f:
    ...     _ = f.write('''<VTKFile type="RectilinearGrid" version="0.1">
    ... <RectilinearGrid WholeExtent="0 1 0 1 0 1"><Piece Extent="0 1 0 1 0 1">
    ... <Coordinates>
    ... <DataArray type="Float64" format="ascii">-1 1</DataArray>
    ... <DataArray type="Float64" format="ascii">-2 2</DataArray>
    ... <DataArray type="Float64" format="ascii">0 3</DataArray>
    ... </Coordinates></Piece></RectilinearGrid></VTKFile>''')
    >>> d = read_vtk(p)
    >>> d.kind, [c.tolist() for c in d.coordinates]
    ('rectilinear_grid', [[-1.0, 1.0], [-2.0, 2.0], [0.0, 3.0]])
    """
    path = str(Path(path))
    with open(path, "rb") as f:
        raw = f.read()
    flavour = _sniff_bytes(raw[:4096])
    if flavour is None:
        raise VTKFormatError(
            "not a VTK file (neither a legacy '# vtk DataFile' header nor "
            "an XML <VTKFile> element)",
            path=path,
        )
    try:
        if flavour == "legacy":
            return read_legacy(path, raw, arrays=arrays, geometry=geometry)
        return read_xml(
            path, raw, read_blocks=blocks, arrays=arrays, geometry=geometry, read_child=read_vtk
        )
    except VTKFormatError:
        raise
    except (ValueError, IndexError, KeyError, TypeError, OverflowError, MemoryError) as err:
        # numbers that do not parse, counts that do not fit: one error type for the user
        raise VTKFormatError(f"malformed VTK data: {err}", path=path) from err


def write_vtk(
    path: str | os.PathLike,
    data: VTKData,
    *,
    format: str = "legacy",
    binary: bool = False,
    compressor: str | None = None,
    header_type: str = "UInt32",
    appended: bool = False,
    version: str = "5.1",
) -> None:
    """Write polydata, unstructured or rectilinear :class:`VTKData` (atomically).

    Meant for round trips, fixtures and benchmark data; LIGGGHTS' own layouts are
    covered: legacy 5.1 (``OFFSETS``/``CONNECTIVITY``) or classic (``version=
    "4.2"``), ASCII or BINARY, with ``FIELD`` arrays; XML ascii, inline base64 or
    raw appended, optionally zlib-compressed, with UInt32 or UInt64 headers.

    Parameters
    ----------
    path : str or path-like
        Output file (written to a temporary file in the same folder, then renamed).
    data : VTKData
        What to write (``point_data``/``cell_data`` as FIELD/DataArrays).
    format : {"legacy", "xml"}
        Legacy ``.vtk`` or XML (``.vtp``/``.vtu``/``.vtr`` by ``data.kind``).
    binary : bool
        Legacy: BINARY instead of ASCII. XML: base64 or appended binary instead
        of ascii.
    compressor : {None, "zlib"}
        XML binary only.
    header_type : {"UInt32", "UInt64"}
        XML binary block-header type.
    appended : bool
        XML: raw ``<AppendedData>`` instead of inline base64.
    version : str
        Legacy version line; ``"5.1"`` writes OFFSETS/CONNECTIVITY, anything
        else the classic ``n size`` cell lists.

    Examples
    --------
    >>> import os, tempfile
    >>> import numpy as np
    >>> from granxr.io.vtk.model import VTK_TRIANGLE, VTKData
    >>> d = VTKData(kind="polydata", path="", points=np.eye(3, dtype=np.float32),
    ...             connectivity=np.arange(3), offsets=np.array([0, 3]),
    ...             cell_types=np.array([VTK_TRIANGLE], np.uint8),
    ...             cell_data={"wear": np.array([0.5])})
    >>> p = os.path.join(tempfile.mkdtemp(), "tri.vtp")
    >>> write_vtk(p, d, format="xml", binary=True, compressor="zlib")
    >>> read_vtk(p).cell_data["wear"].tolist()
    [0.5]
    """
    if format == "legacy":
        blob = write_legacy(data, binary=binary, version=version)
    elif format == "xml":
        blob = write_xml(
            data,
            encoding="binary" if binary else "ascii",
            compressor=compressor if binary else None,
            header_type=header_type,
            appended=appended and binary,
        )
    else:
        raise ValueError(f"format must be 'legacy' or 'xml', not {format!r}")
    with atomic_path(path, overwrite=True) as tmp:
        tmp.write_bytes(blob)
