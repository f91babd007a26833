"""Regions for particle selection: ``Box``, ``Sphere``, ``Cylinder``, ``Slab``, ``Plane``.

Re-exported from :mod:`granxr.analysis.regions`; combine with ``&``, ``|``, ``~``.

Examples
--------
>>> import granxr
>>> region = granxr.regions.Slab("z", 0.0, 1e-3) & ~granxr.regions.Sphere([0, 0, 0], 1e-4)
>>> region.contains_points([[0.0, 0.0, 5e-4]]).tolist()
[True]
"""

from granxr.analysis.regions import Box, Cylinder, Plane, Region, Slab, Sphere, axis_vector

__all__ = ["Region", "Box", "Sphere", "Cylinder", "Slab", "Plane", "axis_vector"]
