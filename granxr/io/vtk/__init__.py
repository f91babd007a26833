"""VTK files: the data model (:class:`VTKData`), legacy and XML readers, particle series and
the ParaView writer.

Modules: :mod:`~granxr.io.vtk.model` (data model, :func:`read_vtk`, :func:`write_vtk`),
:mod:`~granxr.io.vtk.legacy`, :mod:`~granxr.io.vtk.xml`, :mod:`~granxr.io.vtk.particles`
(``open_vtk_trajectory``), :mod:`~granxr.io.vtk.write` (``to_vtk``). The generic reader's
public names are re-exported here (``granxr.io.vtk.read_vtk``, ``write_vtk``, ...).
"""

from granxr.io.vtk.generic import read_vtk, write_vtk
from granxr.io.vtk.model import VTKBlock, VTKData, sniff_vtk

__all__ = ["VTKBlock", "VTKData", "read_vtk", "sniff_vtk", "write_vtk"]
