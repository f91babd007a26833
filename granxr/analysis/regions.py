"""Geometric regions for selecting particles: Box, Sphere, Cylinder, Slab, Plane.

Regions combine with ``&`` (intersection), ``|`` (union) and ``~``
(complement). ``region.contains(ds)`` gives a boolean ``(frame, particle)``
DataArray — lazy on dask-backed Datasets — that is True where a particle
exists and its centre is inside (boundaries included); absent particles are
never inside, not even of a complement. ``region.contains_points(points)``
does the same for a plain ``(..., 3)`` array.

Containment is tested on particle *centres*; the packing fraction of a region
(which counts the part of each sphere inside) lives in
:mod:`granxr.analysis.structure`. Regions ignore periodic images.

Examples
--------
>>> from granxr.regions import Box, Sphere
>>> from granxr.testing import make_trajectory
>>> ds = make_trajectory(n_particles=200, n_frames=2, seed=0)
>>> inside = (Box([0, 0, 0], [0.005, 0.01, 0.01]) & ~Sphere([0, 0, 0], 0.003)).contains(ds)
>>> inside.dims, inside.dtype
(('frame', 'particle'), dtype('bool'))
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import xarray as xr

from granxr.analysis._frames import require_variables

__all__ = ["Region", "Box", "Sphere", "Cylinder", "Slab", "Plane", "axis_vector"]

_AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}


def axis_vector(axis: str | Sequence[float]) -> np.ndarray:
    """Unit vector for ``"x"``, ``"y"``, ``"z"`` or any non-zero 3-vector.

    Examples
    --------
    >>> axis_vector("y").tolist(), axis_vector([0, 3, 4]).tolist()
    ([0.0, 1.0, 0.0], [0.0, 0.6, 0.8])
    """
    if isinstance(axis, str):
        try:
            return np.array(_AXES[axis.lower()])
        except KeyError:
            raise ValueError(f"axis must be 'x', 'y', 'z' or a 3-vector, got {axis!r}") from None
    vec = np.asarray(axis, dtype=float).reshape(-1)
    norm = np.linalg.norm(vec) if vec.size == 3 else 0.0
    if vec.size != 3 or not np.isfinite(norm) or norm == 0:
        raise ValueError(f"axis must be a non-zero 3-vector, got {axis!r}")
    return vec / norm


def _vec3(value: Sequence[float], name: str) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float).reshape(-1)  # a copy: regions are values
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be 3 finite numbers, got {value!r}") from None
    if arr.size != 3 or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be 3 finite numbers, got {value!r}")
    return _frozen(arr)


def _frozen(arr: np.ndarray) -> np.ndarray:
    arr.flags.writeable = False  # regions compare and hash by value, so they do not change
    return arr


def _hashable(value: Any) -> Any:
    return tuple(value.tolist()) if isinstance(value, np.ndarray) else value


class Region:
    """Base class: a set of points in space, combinable with ``&``, ``|``, ``~``.

    Regions are values: two regions of the same class and parameters are equal (and
    hash alike), so they can be fields of frozen dataclasses such as
    :class:`granxr.simulation.scene.Scene`.
    """

    def _key(self) -> tuple:
        return tuple((k, _hashable(v)) for k, v in sorted(vars(self).items())
                     if not k.startswith("_"))  # fmt: skip

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return self._key() == other._key()

    def __hash__(self) -> int:
        return hash((type(self).__name__, self._key()))

    def _inside(self, x: Any, y: Any, z: Any) -> Any:  # pragma: no cover - abstract
        raise NotImplementedError

    def contains(self, ds: xr.Dataset) -> xr.DataArray:
        """Boolean DataArray: particle present and centre inside (boundary included).

        Parameters
        ----------
        ds : xarray.Dataset
            Particles Dataset with ``x``, ``y``, ``z``.

        Returns
        -------
        xarray.DataArray of bool
            Same dims as ``ds.x`` (``(frame, particle)``); lazy on dask.

        Examples
        --------
        >>> from granxr.testing import make_trajectory
        >>> ds = make_trajectory(n_particles=10, n_frames=3, seed=1, insert_over_time=True)
        >>> [int(n) for n in (~Sphere([0, 0, 0], 1e-9)).contains(ds).sum("particle")]
        [3, 7, 10]
        """
        require_variables(ds, ["x", "y", "z"], "region containment")
        x, y, z = ds["x"], ds["y"], ds["z"]
        present = x.notnull() & y.notnull() & z.notnull()
        out = (self._inside(x, y, z) & present).rename("inside")
        out.attrs = {"long_name": f"inside {self!r}"}
        return out

    def contains_points(self, points: np.ndarray) -> np.ndarray:
        """Boolean array for points of shape ``(..., 3)`` (NaN points are outside).

        Examples
        --------
        >>> Sphere([0, 0, 0], 1.0).contains_points([[0, 0, 1], [0, 0, 1.1]]).tolist()
        [True, False]
        """
        pts = np.asarray(points, dtype=float)
        x, y, z = pts[..., 0], pts[..., 1], pts[..., 2]
        return np.asarray(self._inside(x, y, z)) & np.all(np.isfinite(pts), axis=-1)

    @property
    def volume(self) -> float:
        """Exact volume (``inf`` for unbounded regions); not defined for combinations."""
        raise TypeError(f"{type(self).__name__} has no closed-form volume")

    def __and__(self, other: Region) -> Region:
        return _Combined("&", self, _check(other))

    def __or__(self, other: Region) -> Region:
        return _Combined("|", self, _check(other))

    def __invert__(self) -> Region:
        return _Not(self)


def _check(other: Any) -> Region:
    if not isinstance(other, Region):
        raise TypeError(f"regions combine only with regions, not {type(other).__name__}")
    return other


class _Combined(Region):
    def __init__(self, op: str, left: Region, right: Region) -> None:
        self.op, self.left, self.right = op, left, right

    def _inside(self, x, y, z):
        a, b = self.left._inside(x, y, z), self.right._inside(x, y, z)
        return (a & b) if self.op == "&" else (a | b)

    def __repr__(self) -> str:
        return f"({self.left!r} {self.op} {self.right!r})"


class _Not(Region):
    def __init__(self, inner: Region) -> None:
        self.inner = inner

    def _inside(self, x, y, z):
        return ~self.inner._inside(x, y, z)

    def __repr__(self) -> str:
        return f"~{self.inner!r}"


class Box(Region):
    """Axis-aligned box ``lo <= (x, y, z) <= hi``.

    Parameters
    ----------
    lo, hi : sequence of 3 float
        Opposite corners.

    Examples
    --------
    >>> b = Box([0, 0, 0], [1, 2, 3])
    >>> b.volume, b.contains_points([[0.5, 2.0, 0.0], [1.5, 1, 1]]).tolist()
    (6.0, [True, False])
    """

    def __init__(self, lo: Sequence[float], hi: Sequence[float]) -> None:
        self.lo, self.hi = _vec3(lo, "lo"), _vec3(hi, "hi")
        if np.any(self.hi < self.lo):
            raise ValueError(f"Box needs lo <= hi, got lo={lo!r}, hi={hi!r}")

    def _inside(self, x, y, z):
        lo, hi = self.lo, self.hi
        return (
            (x >= lo[0]) & (x <= hi[0]) & (y >= lo[1]) & (y <= hi[1]) & (z >= lo[2]) & (z <= hi[2])
        )

    @property
    def volume(self) -> float:
        return float(np.prod(self.hi - self.lo))

    def __repr__(self) -> str:
        return f"Box(lo={self.lo.tolist()}, hi={self.hi.tolist()})"


class Sphere(Region):
    """Ball of ``radius`` around ``center``.

    Examples
    --------
    >>> round(Sphere([0, 0, 0], 1.0).volume, 6)
    4.18879
    """

    def __init__(self, center: Sequence[float], radius: float) -> None:
        self.center = _vec3(center, "center")
        self.radius = float(radius)
        if not self.radius >= 0:
            raise ValueError(f"Sphere radius must be >= 0, got {radius!r}")

    def _inside(self, x, y, z):
        c = self.center
        return (x - c[0]) ** 2 + (y - c[1]) ** 2 + (z - c[2]) ** 2 <= self.radius**2

    @property
    def volume(self) -> float:
        return 4.0 / 3.0 * np.pi * self.radius**3

    def __repr__(self) -> str:
        return f"Sphere(center={self.center.tolist()}, radius={self.radius!r})"


class Cylinder(Region):
    """Circular cylinder along any axis.

    Parameters
    ----------
    center : sequence of 3 float
        A point on the axis (the middle of the cylinder when ``height`` is finite).
    radius : float
    axis : {'x', 'y', 'z'} or sequence of 3 float
        Axis direction.
    height : float
        Length along the axis, centred on ``center``; ``inf`` (default) for an
        infinite cylinder.

    Raises
    ------
    TypeError
        For the LIGGGHTS-style call ``Cylinder(dim, (c1, c2), radius, lo, hi)`` of the
        former ``granxr.simulation.scene.Cylinder``: that is :meth:`from_bounds`.

    Examples
    --------
    >>> c = Cylinder([0, 0, 0.5], 1.0, axis="z", height=1.0)
    >>> round(c.volume, 6), c.contains_points([[0.6, 0.6, 0.9], [0.8, 0.8, 0.5]]).tolist()
    (3.141593, [True, False])
    >>> Cylinder.from_bounds("z", (0.0, 0.0), 1.0, 0.0, 1.0).center.tolist()
    [0.0, 0.0, 0.5]
    """

    def __init__(
        self,
        center: Sequence[float],
        radius: float,
        axis: str | Sequence[float] = "z",
        height: float = np.inf,
        *old_style: Any,
    ) -> None:
        # a letter as centre or a fifth argument: the former scene Cylinder(dim, c, r, lo, hi)
        if isinstance(center, str) or old_style:
            raise TypeError(
                f"Cylinder(center, radius, axis='z', height=inf) takes a 3-vector center, got "
                f"{center!r}; the LIGGGHTS-style Cylinder(dim, (c1, c2), radius, lo, hi) of the "
                "former granxr.simulation.scene.Cylinder is Cylinder.from_bounds(dim, (c1, c2), "
                "radius, lo, hi)"
            )
        self.center = _vec3(center, "center")
        self.radius = float(radius)
        self.axis = _frozen(axis_vector(axis))
        self.height = float(height)
        if not self.radius >= 0 or not self.height >= 0:
            raise ValueError(
                f"Cylinder needs radius >= 0 and height >= 0, got {radius!r}, {height!r}"
            )

    @classmethod
    def from_bounds(
        cls,
        dim: str,
        center: Sequence[float],
        radius: float,
        lo: float = -np.inf,
        hi: float = np.inf,
    ) -> Cylinder:
        """LIGGGHTS ``region cylinder dim c1 c2 radius lo hi`` style construction."""
        if dim not in _AXES:
            raise ValueError(f"dim must be 'x', 'y' or 'z', got {dim!r}")
        if np.isinf(lo) and np.isinf(hi):
            lo = hi = 0.0
            height = np.inf
        elif np.isfinite(lo) and np.isfinite(hi):
            height = hi - lo
        else:  # half-infinite: an infinite Cylinder & a Plane says it more clearly
            raise ValueError("Cylinder.from_bounds needs both lo and hi finite, or neither")
        point = np.insert(np.asarray(center, float), "xyz".index(dim), 0.5 * (lo + hi))
        out = cls(point, radius, dim, height)
        if np.isfinite(height):
            out._bounds = (float(lo), float(hi))  # as given: axis_bounds() returns them exactly
        return out

    def axis_bounds(self) -> tuple[str, tuple[float, float], float, float]:
        """The LIGGGHTS ``region cylinder`` description ``(dim, (c1, c2), lo, hi)``.

        The inverse of :meth:`from_bounds` (exactly the numbers it was given).

        Raises
        ------
        ValueError
            If the axis is not x, y or z, or the cylinder is infinite.

        Examples
        --------
        >>> Cylinder.from_bounds("x", (1.0, 2.0), 0.5, 0.1, 0.3).axis_bounds()
        ('x', (1.0, 2.0), 0.1, 0.3)
        >>> Cylinder([0, 0, 1], 0.5, "z", 2.0).axis_bounds()
        ('z', (0.0, 0.0), 0.0, 2.0)
        """
        dims = [d for d, vec in _AXES.items() if np.array_equal(self.axis, vec)]
        if not dims or not np.isfinite(self.height):
            raise ValueError(f"{self!r} is not an axis-aligned cylinder of finite height")
        k = "xyz".index(dims[0])
        c1, c2 = (float(c) for i, c in enumerate(self.center) if i != k)
        bounds = getattr(self, "_bounds", None)
        if bounds is None:
            half = 0.5 * self.height
            bounds = (float(self.center[k] - half), float(self.center[k] + half))
        return dims[0], (c1, c2), bounds[0], bounds[1]

    def _inside(self, x, y, z):
        c, a = self.center, self.axis
        dx, dy, dz = x - c[0], y - c[1], z - c[2]
        along = dx * a[0] + dy * a[1] + dz * a[2]
        radial2 = dx**2 + dy**2 + dz**2 - along**2
        inside = radial2 <= self.radius**2
        if np.isfinite(self.height):
            inside = inside & (abs(along) <= 0.5 * self.height)
        return inside

    @property
    def volume(self) -> float:
        return np.pi * self.radius**2 * self.height

    def __repr__(self) -> str:
        return (
            f"Cylinder(center={self.center.tolist()}, radius={self.radius!r}, "
            f"axis={self.axis.tolist()}, height={self.height!r})"
        )


class Slab(Region):
    """Points between two parallel planes: ``lo <= p . axis <= hi``.

    Parameters
    ----------
    axis : {'x', 'y', 'z'} or sequence of 3 float
        Slab normal (normalised).
    lo, hi : float
        Bounds of the projection on the normal.

    Examples
    --------
    >>> s = Slab("z", 0.0, 1e-3)
    >>> s.contains_points([[5, 5, 5e-4], [0, 0, 2e-3]]).tolist(), s.volume
    ([True, False], inf)
    """

    def __init__(self, axis: str | Sequence[float], lo: float, hi: float) -> None:
        self.axis = _frozen(axis_vector(axis))
        self.lo, self.hi = float(lo), float(hi)
        if not self.hi >= self.lo:
            raise ValueError(f"Slab needs lo <= hi, got {lo!r}, {hi!r}")

    def _inside(self, x, y, z):
        a = self.axis
        along = x * a[0] + y * a[1] + z * a[2]
        return (along >= self.lo) & (along <= self.hi)

    @property
    def volume(self) -> float:
        return np.inf if self.hi > self.lo else 0.0

    def __repr__(self) -> str:
        return f"Slab(axis={self.axis.tolist()}, lo={self.lo!r}, hi={self.hi!r})"


class Plane(Region):
    """Half-space on the side a plane's normal points to: ``(p - point) . normal >= 0``.

    Also the geometry of a flat wall (see
    :func:`granxr.analysis.neighbors.wall_contacts`) and of a flux plane.

    Parameters
    ----------
    point : sequence of 3 float
        Any point of the plane.
    normal : {'x', 'y', 'z'} or sequence of 3 float
        Normal (normalised); the region is the side it points to.

    Examples
    --------
    >>> above = Plane([0, 0, 0.1], "z")
    >>> above.contains_points([[0, 0, 0.2], [0, 0, 0.0]]).tolist()
    [True, False]
    >>> above.signed_distance([[3, 4, 0.5]]).round(6).tolist()
    [0.4]
    """

    def __init__(self, point: Sequence[float], normal: str | Sequence[float]) -> None:
        self.point = _vec3(point, "point")
        self.normal = _frozen(axis_vector(normal))

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """Distance of points from the plane, positive on the normal's side."""
        return (np.asarray(points, dtype=float) - self.point) @ self.normal

    def _inside(self, x, y, z):
        n, p = self.normal, self.point
        return (x - p[0]) * n[0] + (y - p[1]) * n[1] + (z - p[2]) * n[2] >= 0

    @property
    def volume(self) -> float:
        return np.inf

    def __repr__(self) -> str:
        return f"Plane(point={self.point.tolist()}, normal={self.normal.tolist()})"
