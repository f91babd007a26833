"""Images of packings: slab cross-sections, voxel occupancy, and image stacks on disk.

:func:`slice_image` rasterises the exact cross-section of every sphere with a
slab ``lo <= axis <= hi``: the part of a sphere inside the slab projects onto
the slice plane as a disc of radius ``R`` when its centre lies in the slab,
``sqrt(R^2 - d^2)`` when the centre is a distance ``d < R`` outside (with
``lo == hi`` this is the plane section). A pixel is solid when its centre is
inside a disc, which is what an X-ray CT slice of that thickness shows
(PyGran's ``imaging.slice``, used for the XRCT comparison). Discs are filled
row by row (scanline spans and a running sum), so the cost is proportional to
the solid pixels' rows, not to pixels x particles. :func:`voxelize` stacks
plane sections into a 3-D occupancy grid. Periodic images of spheres that
reach across a periodic face are drawn too.

Both work per frame (``(frame, ...)`` outputs for multi-frame Datasets, lazy
on dask). :func:`write_images` writes an image stack with Pillow (the imaging
library matplotlib depends on): PNG, TIFF or BMP, 8-bit grey, atomically.

Examples
--------
>>> from granxr.testing import cubic_lattice
>>> from granxr.analysis.imaging import slice_image
>>> ds = cubic_lattice("sc", cells=2, spacing=1.0, radius=0.4).isel(frame=0)
>>> img = slice_image(ds, 0.25, 0.25, resolution=0.05)  # through the sphere centres
>>> img.dims, img.shape
(('y', 'x'), (40, 40))
>>> round(float(img.mean()), 2)  # exact 4 pi 0.4^2 / 4 = 0.503; 8 pixels per radius
0.52
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Literal

import numpy as np
import xarray as xr

from granxr._atomic import atomic_path
from granxr.analysis import _frames as fr

__all__ = ["slice_image", "voxelize", "write_images", "solid_fraction_exact"]


def _pixel_axis(lo: float, hi: float, h: float) -> tuple[np.ndarray, int]:
    n = max(1, int(np.ceil((hi - lo) / h - 1e-9)))
    return lo + (np.arange(n) + 0.5) * h, n


def _ranges(first: np.ndarray, lengths: np.ndarray, runs: bool = True):
    """Concatenated integer ranges ``first[i] .. first[i] + lengths[i] - 1``, and the ``i`` of each.

    Built with one cumulative sum (cheaper than ``np.repeat`` on large outputs);
    ``runs=False`` skips the ``i`` (returned as None).
    """
    keep = np.flatnonzero(lengths > 0)
    first, lengths = first[keep], lengths[keep]
    total = int(lengths.sum())
    if total == 0:
        return np.empty(0, np.int64), np.empty(0, np.int64)
    starts = np.cumsum(lengths) - lengths
    step = np.ones(total, dtype=np.int64)
    step[0] = first[0]
    step[starts[1:]] = first[1:] - (first[:-1] + lengths[:-1] - 1)
    if not runs:
        return np.cumsum(step), None
    run = np.zeros(total, dtype=np.int64)
    run[starts[1:]] = 1
    return np.cumsum(step), keep[np.cumsum(run)]


def _raster(cu, cv, rho, plane, shape, u0, v0, h):
    """Fill discs (centre cu, cv; radius rho) into planes of a boolean (planes, nv, nu) grid.

    Pixel (k, j, i) has its centre at (u0 + (i + 1/2) h, v0 + (j + 1/2) h) and
    is solid when that centre lies inside a disc of plane k. Work is
    proportional to the covered pixel rows and pixels, not to the image size.
    """
    n_planes, nv, nu = shape
    out = np.zeros(n_planes * nv * nu, dtype=bool)
    if len(rho):
        j_lo = np.clip(np.ceil((cv - rho - v0) / h - 0.5), 0, nv).astype(np.int64)
        j_hi = np.clip(np.floor((cv + rho - v0) / h - 0.5), -1, nv - 1).astype(np.int64)
        j, disc = _ranges(j_lo, np.maximum(j_hi - j_lo + 1, 0))
        dv = v0 + (j + 0.5) * h - cv[disc]
        half = np.sqrt(np.maximum(rho[disc] ** 2 - dv**2, 0.0))
        i_lo = np.clip(np.ceil((cu[disc] - half - u0) / h - 0.5), 0, nu).astype(np.int64)
        i_hi = np.clip(np.floor((cu[disc] + half - u0) / h - 0.5), -1, nu - 1).astype(np.int64)
        first = (plane[disc] * nv + j) * nu + i_lo  # flat index of each span's first pixel
        out[_ranges(first, np.maximum(i_hi - i_lo + 1, 0), runs=False)[0]] = True
    return out.reshape(shape)


def _layout(axis: str | int):
    k = fr.axis_index(axis)
    u, v = [d for d in range(3) if d != k]
    return k, u, v


def _extent(ds: xr.Dataset, extent, dims: Sequence[int]) -> list[tuple[float, float]]:
    if extent is not None:
        if len(extent) != len(dims):
            raise ValueError(f"extent must hold {len(dims)} (lo, hi) pairs, got {extent!r}")
        return [(float(a), float(b)) for a, b in extent]
    if "box_lo" in ds and "box_hi" in ds:
        first = fr.first_box_params(ds, "imaging")
        return [(float(first[d]), float(first[3 + d])) for d in dims]
    pos = fr.coordinates(ds)
    r = ds["radius"]
    return [(float((pos[d] - r).min()), float((pos[d] + r).max())) for d in dims]


def _default_resolution(ds: xr.Dataset) -> float:
    return float(ds["radius"].min()) / 10.0


def _slice_frame(x, y, z, r, box_par, *, k, u, v, lo, hi, grid, periodic):
    c = (x, y, z)[k]
    ok = np.isfinite(c) & np.isfinite(r)
    if not periodic[k]:  # only spheres reaching into the slab (images could, along k)
        ok &= np.abs(c - np.clip(c, lo, hi)) < r
    pos = np.stack([x[ok], y[ok], z[ok]], axis=1)
    r = r[ok]
    ok = np.all(np.isfinite(pos), axis=1)
    pos, r = pos[ok], r[ok]
    (u0, nu), (v0, nv), h = grid
    box = fr.make_box(box_par, periodic)
    bb_lo, bb_hi = np.empty(3), np.empty(3)
    bb_lo[[k, u, v]] = lo, u0, v0
    bb_hi[[k, u, v]] = hi, u0 + nu * h, v0 + nv * h
    pos, r = fr.periodic_images(pos, r, box, bb_lo, bb_hi)
    c = pos[:, k]
    d = np.where(c < lo, lo - c, np.where(c > hi, c - hi, 0.0))
    cut = d < r
    rho = np.sqrt(r[cut] ** 2 - d[cut] ** 2)
    plane = np.zeros(int(cut.sum()), dtype=np.int64)
    return _raster(pos[cut, u], pos[cut, v], rho, plane, (1, nv, nu), u0, v0, h)[0]


def slice_image(
    ds: xr.Dataset,
    lo: float,
    hi: float,
    *,
    axis: Literal["x", "y", "z"] = "z",
    resolution: float | None = None,
    extent: Sequence[tuple[float, float]] | None = None,
) -> xr.DataArray:
    """Binary image of the spheres' cross-sections with the slab ``lo <= axis <= hi``.

    Parameters
    ----------
    ds : xarray.Dataset
        Particles Dataset (one frame, or many: the result then has ``frame``)
        with ``x, y, z, radius``.
    lo, hi : float
        Slab bounds along ``axis`` (``lo == hi``: a plane section).
    axis : {'x', 'y', 'z'}
        Slab normal. The image axes are the other two in order
        (``z`` → rows ``y``, columns ``x``; ``y`` → ``z``, ``x``; ``x`` → ``z``, ``y``).
    resolution : float, optional
        Pixel size (length per pixel). Default: a tenth of the smallest radius.
    extent : sequence of two (lo, hi), optional
        Image extent along the column axis then the row axis; default the
        simulation box (or the particles' bounds). Rounded up to whole pixels.

    Returns
    -------
    xarray.DataArray
        Boolean ``([frame,] row_axis, column_axis)`` with pixel-centre
        coordinates in physical units; True is solid.

    Examples
    --------
    >>> from granxr.testing import cubic_lattice
    >>> ds = cubic_lattice("sc", cells=1, spacing=1.0, radius=0.25)
    >>> img = slice_image(ds, 0.0, 0.0, axis="x", resolution=0.1)  # the plane x = 0 misses it
    >>> img.dims, bool(img.any())
    (('frame', 'z', 'y'), False)
    """
    fr.require_variables(ds, [*fr.AXES, "radius"], "slice_image")
    lo, hi = float(lo), float(hi)
    if not hi >= lo:
        raise ValueError(f"slice_image needs lo <= hi, got {lo}, {hi}")
    k, u, v = _layout(axis)
    h = float(resolution) if resolution is not None else _default_resolution(ds)
    if not h > 0:
        raise ValueError(f"resolution must be > 0, got {resolution}")
    (ua, ub), (va, vb) = _extent(ds, extent, (u, v))
    cu, nu = _pixel_axis(ua, ub, h)
    cv, nv = _pixel_axis(va, vb, h)
    row, col = fr.AXES[v], fr.AXES[u]
    img = fr.per_frame(
        _slice_frame,
        [*fr.coordinates(ds), ds["radius"], fr.box_params(ds)],
        [["particle"]] * 4 + [["box_param"]],
        output_core_dims=[row, col],
        output_sizes={row: nv, col: nu},
        output_dtype=bool,
        kwargs={
            "k": k,
            "u": u,
            "v": v,
            "lo": lo,
            "hi": hi,
            "grid": ((ua, nu), (va, nv), h),
            "periodic": fr.periodic(ds),
        },
    )
    units = ds["x"].attrs.get("units", "m")
    img = img.assign_coords({row: (row, cv, {"units": units}), col: (col, cu, {"units": units})})
    img.attrs.update(
        long_name=f"solid in slab {lo:g} <= {fr.AXES[k]} <= {hi:g}",
        units="1",
        axis=fr.AXES[k],
        slab=(lo, hi),
        resolution=h,
    )
    return img.rename("solid")


def _voxel_frame(x, y, z, r, box_par, *, grid, periodic):
    pos = np.stack([x, y, z], axis=1)
    ok = np.all(np.isfinite(pos), axis=1) & np.isfinite(r)
    pos, r = pos[ok], r[ok]
    (x0, nx), (y0, ny), (z0, nz), h = grid
    box = fr.make_box(box_par, periodic)
    pos, r = fr.periodic_images(
        pos, r, box, np.array([x0, y0, z0]), np.array([x0 + nx * h, y0 + ny * h, z0 + nz * h])
    )
    # every sphere becomes one disc per voxel plane it crosses
    k_lo = np.clip(np.ceil((pos[:, 2] - r - z0) / h - 0.5), 0, nz).astype(np.int64)
    k_hi = np.clip(np.floor((pos[:, 2] + r - z0) / h - 0.5), -1, nz - 1).astype(np.int64)
    plane, sphere = _ranges(k_lo, np.maximum(k_hi - k_lo + 1, 0))
    dz = z0 + (plane + 0.5) * h - pos[sphere, 2]
    rho = np.sqrt(np.maximum(r[sphere] ** 2 - dz**2, 0.0))
    return _raster(pos[sphere, 0], pos[sphere, 1], rho, plane, (nz, ny, nx), x0, y0, h)


def voxelize(
    ds: xr.Dataset,
    resolution: float,
    *,
    bounds: Sequence[tuple[float, float]] | None = None,
) -> xr.DataArray:
    """3-D boolean occupancy: a voxel is solid when its centre lies inside a sphere.

    Parameters
    ----------
    ds : xarray.Dataset
        Particles Dataset with ``x, y, z, radius`` (one frame or many).
    resolution : float
        Voxel edge length.
    bounds : sequence of three (lo, hi), optional
        Grid extent along x, y, z; default the simulation box (or the particles'
        bounds), rounded up to whole voxels.

    Returns
    -------
    xarray.DataArray
        Boolean ``([frame,] z, y, x)`` with voxel-centre coordinates.

    Examples
    --------
    >>> from granxr.testing import cubic_lattice
    >>> ds = cubic_lattice("sc", cells=2, spacing=1.0, radius=0.5)
    >>> vox = voxelize(ds, 0.05)
    >>> vox.shape, round(float(vox.mean()), 2)  # exact pi / 6 = 0.524
    ((1, 40, 40, 40), 0.53)
    """
    fr.require_variables(ds, [*fr.AXES, "radius"], "voxelize")
    h = float(resolution)
    if not h > 0:
        raise ValueError(f"resolution must be > 0, got {resolution}")
    ext = _extent(ds, bounds, (0, 1, 2))
    axes = [_pixel_axis(a, b, h) for a, b in ext]
    sizes = {"z": axes[2][1], "y": axes[1][1], "x": axes[0][1]}
    vox = fr.per_frame(
        _voxel_frame,
        [*fr.coordinates(ds), ds["radius"], fr.box_params(ds)],
        [["particle"]] * 4 + [["box_param"]],
        output_core_dims=["z", "y", "x"],
        output_sizes=sizes,
        output_dtype=bool,
        kwargs={
            "grid": tuple((e[0], n) for e, (_, n) in zip(ext, axes, strict=True)) + (h,),
            "periodic": fr.periodic(ds),
        },
    )
    units = ds["x"].attrs.get("units", "m")
    vox = vox.assign_coords({a: (a, axes[d][0], {"units": units}) for d, a in enumerate(fr.AXES)})
    vox.attrs.update(long_name="solid voxels", units="1", resolution=h)
    return vox.rename("solid")


def solid_fraction_exact(
    ds: xr.Dataset,
    lo: float,
    hi: float,
    *,
    axis: Literal["x", "y", "z"] = "z",
    extent: Sequence[tuple[float, float]],
) -> float:
    """Exact solid area fraction of a slab image of non-overlapping discs (the oracle).

    Sums ``pi rho^2`` of the cross-section discs; valid when the discs do not
    overlap each other and lie inside ``extent`` (one frame, no periodic images).

    Examples
    --------
    >>> from granxr.testing import cubic_lattice
    >>> ds = cubic_lattice("sc", cells=2, spacing=1.0, radius=0.4).isel(frame=0)
    >>> round(solid_fraction_exact(ds, 0.25, 0.25, extent=[(0, 2), (0, 2)]), 4)
    0.5027
    """
    k, _, _ = _layout(axis)
    fr.require_variables(ds, [fr.AXES[k], "radius"], "solid_fraction_exact")
    c = np.asarray(ds[fr.AXES[k]].values, float).ravel()
    r = np.asarray(ds["radius"].values, float).ravel()
    ok = np.isfinite(c) & np.isfinite(r)
    c, r = c[ok], r[ok]
    d = np.where(c < lo, lo - c, np.where(c > hi, c - hi, 0.0))
    rho2 = np.where(d < r, r**2 - d**2, 0.0)
    (ua, ub), (va, vb) = extent
    return float(np.pi * rho2.sum() / ((ub - ua) * (vb - va)))


_FORMATS = {"png": "PNG", "tiff": "TIFF", "tif": "TIFF", "bmp": "BMP"}


def write_images(
    images: xr.DataArray,
    folder: str | os.PathLike,
    *,
    prefix: str = "slice",
    format: Literal["png", "tiff", "bmp"] = "png",
) -> list[Path]:
    """Write a 2-D image or a stack of them as 8-bit grey files (solid = 255).

    Rows are flipped so the first row of the file is the highest coordinate
    (the picture looks like the physical section with the row axis pointing
    up). Each file is written to a temporary name in ``folder`` and renamed.

    Parameters
    ----------
    images : xarray.DataArray
        2-D (one image) or 3-D (a stack along the first dimension, e.g.
        ``frame`` or ``z`` of :func:`voxelize`); boolean or numeric in [0, 1].
    folder : path
        Output folder (created if missing).
    prefix : str
        File names are ``{prefix}_{index:04d}.{format}``.
    format : {'png', 'tiff', 'bmp'}
        Image format (written with Pillow).

    Returns
    -------
    list of pathlib.Path
        The files, in stack order.

    Examples
    --------
    >>> import tempfile
    >>> from granxr.testing import cubic_lattice
    >>> vox = voxelize(cubic_lattice("sc", cells=1, radius=0.4), 0.1).isel(frame=0)
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     paths = write_images(vox, folder, format="tiff")
    ...     len(paths), paths[0].name
    (10, 'slice_0000.tiff')
    """
    from PIL import Image

    fmt = str(format).lower()
    if fmt not in _FORMATS:
        raise ValueError(f"format must be 'png', 'tiff' or 'bmp', got {format!r}")
    data = np.asarray(images.values)
    if data.ndim == 2:
        data = data[None]
    if data.ndim != 3:
        raise ValueError(f"write_images needs a 2-D image or a 3-D stack, got dims {images.dims}")
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for index, frame in enumerate(data):
        grey = np.clip(np.nan_to_num(frame.astype(float)), 0.0, 1.0)
        pixels = np.ascontiguousarray((grey[::-1] * 255).round().astype(np.uint8))
        target = folder / f"{prefix}_{index:04d}.{fmt}"
        with atomic_path(target, overwrite=True) as tmp, open(tmp, "wb") as handle:
            Image.fromarray(pixels).save(handle, format=_FORMATS[fmt])
        paths.append(target)
    return paths
