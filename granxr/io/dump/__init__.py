"""LIGGGHTS/LAMMPS dumps: text parsing, binary ``.bin`` dumps, the frame index and its sidecar,
the numba kernel, and the dump writer.

Modules: :mod:`~granxr.io.dump.text` (header and row parsing), :mod:`~granxr.io.dump.binary`,
:mod:`~granxr.io.dump.index` (frame index, series), :mod:`~granxr.io.dump.write`. The text
reader's public names are re-exported here (``granxr.io.dump.read_frame``, ``read_local``, ...).
"""

from granxr.io.dump.text import (
    Frame,
    FrameHeader,
    LocalFrame,
    parse_header,
    parse_rows,
    read_frame,
    read_local,
)

__all__ = [
    "Frame",
    "FrameHeader",
    "LocalFrame",
    "parse_header",
    "parse_rows",
    "read_frame",
    "read_local",
]
