"""STL reader (ASCII and binary) for wall meshes and ``dump mesh/stl`` output.

LIGGGHTS writes ASCII STL with ``%g`` numbers and puts all dumped meshes into
one solid (``solid LIGGGHTS_STL_EXPORT``); input meshes may be ASCII or binary
and may hold several solids. Facets keep their file order (the order
``meshid`` refers to) and vertices are *not* merged.

Examples
--------
>>> import os, tempfile
>>> from granxr.io.stl import read_stl
>>> p = os.path.join(tempfile.mkdtemp(), "wall.stl")
>>> with open(p, "w") as f:
...     _ = f.write('''solid wall
... facet normal 0 0 1
...  outer loop
...   vertex 0 0 0
...   vertex 1 0 0
...   vertex 0 1 0
...  endloop
... endfacet
... endsolid wall
... ''')
>>> mesh = read_stl(p)
>>> mesh.triangles.shape, mesh.solids
((1, 3, 3), [('wall', 0, 1)])
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field

import numpy as np

from granxr.errors import STLFormatError

__all__ = ["STLMesh", "read_stl"]

_FLOAT = rb"([-+0-9.eEinfaINFA]+)"
_VERTEX = re.compile(rb"vertex\s+" + _FLOAT + rb"\s+" + _FLOAT + rb"\s+" + _FLOAT)
_NORMAL = re.compile(rb"facet\s+normal\s+" + _FLOAT + rb"\s+" + _FLOAT + rb"\s+" + _FLOAT)
_SOLID = re.compile(rb"^[ \t]*solid(?:[ \t]+([^\r\n]*))?\r?$", re.M)


@dataclass
class STLMesh:
    """Triangles of an STL file.

    Attributes
    ----------
    path : str
        The file.
    triangles : numpy.ndarray
        ``(n_facets, 3, 3)`` float64 vertex coordinates, in file order.
    normals : numpy.ndarray
        ``(n_facets, 3)`` facet normals as written (may be zero or unnormalised).
    solids : list of (str, int, int)
        Solid name and facet range ``[start, stop)``, in file order.
    """

    path: str
    triangles: np.ndarray
    normals: np.ndarray
    solids: list[tuple[str, int, int]] = field(default_factory=list)


def read_stl(path: str | os.PathLike) -> STLMesh:
    """Read an ASCII or binary STL file (facets in file order, vertices not merged).

    Parameters
    ----------
    path : str or path-like
        The ``.stl`` file.

    Returns
    -------
    STLMesh

    Raises
    ------
    granxr.errors.STLFormatError
        Malformed file (truncated, counts that do not add up); names the file.

    Examples
    --------
    >>> import os, tempfile
    >>> import numpy as np
    >>> p = os.path.join(tempfile.mkdtemp(), "one.stl")  # binary: 80-byte header, count, facets
    >>> facet = np.zeros(1, [("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
    >>> facet["v"] = [[0, 0, 0], [1, 0, 0], [0, 1, 0]]
    >>> with open(p, "wb") as f:
    ...     _ = f.write(bytes(80) + np.uint32(1).tobytes() + facet.tobytes())
    >>> read_stl(p).triangles[0, 1].tolist()
    [1.0, 0.0, 0.0]
    """
    path = os.fspath(path)
    with open(path, "rb") as f:
        raw = f.read()
    head = raw[:512].lstrip()
    if head.startswith(b"solid") and (b"facet" in raw[:4096] or b"endsolid" in raw[:4096]):
        return _read_ascii(path, raw)
    return _read_binary(path, raw)


def _read_ascii(path: str, raw: bytes) -> STLMesh:
    starts = list(_SOLID.finditer(raw))
    triangles, normals, solids = [], [], []
    n_done = 0
    for k, m in enumerate(starts):
        stop = starts[k + 1].start() if k + 1 < len(starts) else len(raw)
        chunk = raw[m.end() : stop]
        name = (m.group(1) or b"").decode("latin-1").strip()
        try:
            verts = np.array(_VERTEX.findall(chunk), dtype=np.float64)
            norms = np.array(_NORMAL.findall(chunk), dtype=np.float64)
        except ValueError as err:
            raise STLFormatError(
                f"solid {name!r}: non-numeric coordinates ({err})", path=path
            ) from None
        n_facets = chunk.count(b"endfacet")
        if verts.shape[0] != 3 * n_facets or norms.shape[0] != n_facets:
            line = raw.count(b"\n", 0, m.start()) + 1
            raise STLFormatError(
                f"solid {name!r}: {n_facets} facets but {verts.shape[0]} "
                f"vertices and {norms.shape[0]} normals (truncated file?)",
                path=path,
                line=line,
            )
        if n_facets and b"endsolid" not in chunk:
            raise STLFormatError(f"solid {name!r} has no 'endsolid' (truncated file?)", path=path)
        triangles.append(verts.reshape(n_facets, 3, 3))
        normals.append(norms.reshape(n_facets, 3))
        solids.append((name, n_done, n_done + n_facets))
        n_done += n_facets
    if not starts:
        raise STLFormatError("no 'solid' in an ASCII STL", path=path)
    return STLMesh(path, np.concatenate(triangles), np.concatenate(normals), solids)


def _read_binary(path: str, raw: bytes) -> STLMesh:
    if len(raw) < 84:
        raise STLFormatError(
            f"not an STL file ({len(raw)} bytes, binary STL needs at least 84)", path=path
        )
    n = int(np.frombuffer(raw, "<u4", count=1, offset=80)[0])
    if len(raw) < 84 + 50 * n:
        raise STLFormatError(
            f"binary STL declares {n} facets but holds {(len(raw) - 84) // 50} (truncated file?)",
            path=path,
        )
    rec = np.dtype([("normal", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
    facets = np.frombuffer(raw, rec, count=n, offset=84)
    name = raw[:80].split(b"\0")[0].decode("latin-1").strip()
    return STLMesh(
        path, facets["v"].astype(np.float64), facets["normal"].astype(np.float64), [(name, 0, n)]
    )
