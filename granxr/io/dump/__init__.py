"""LIGGGHTS/LAMMPS dumps: text parsing, binary ``.bin`` dumps, the frame index and its sidecar,
the C row kernel, and the dump writer.

Modules, each importing only those before it: :mod:`~granxr.io.dump.text` (header and row
parsing; :mod:`~granxr.io.dump._ckernel` loads its C kernel ``_rows.c`` with ctypes),
:mod:`~granxr.io.dump.model` (``FileIndex``, ``SeriesIndex``, the running id union),
:mod:`~granxr.io.dump.binary` (``.bin`` dumps), :mod:`~granxr.io.dump.scan` (one pass over a
text dump),
:mod:`~granxr.io.dump.sidecar` (the cached index file), :mod:`~granxr.io.dump.index`
(``index_file``, ``index_series``, ``read_frame``, ``read_local``), and
:mod:`~granxr.io.dump.write` (``to_dump``). The reader's public names are re-exported here
(``granxr.io.dump.read_frame``, ``read_local``, ``parse_header``, ...).
"""

from granxr.io.dump.index import read_frame, read_local
from granxr.io.dump.text import Frame, FrameHeader, LocalFrame, parse_header, parse_rows

__all__ = [
    "Frame",
    "FrameHeader",
    "LocalFrame",
    "parse_header",
    "parse_rows",
    "read_frame",
    "read_local",
]
