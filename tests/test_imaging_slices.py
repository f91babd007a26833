"""Slice images and voxels: exact against brute force, area fraction against the exact value."""

from __future__ import annotations

import dask
import numpy as np
import pytest
import xarray as xr

from granxr.analysis.imaging import slice_image, solid_fraction_exact, voxelize, write_images
from granxr.testing import cubic_lattice, make_trajectory


class _RaiseOnCompute:
    def __call__(self, dsk, keys, **kwargs):
        raise AssertionError("dask computed something that should have stayed lazy")


def spheres(centers, radii, box=(0.0, 1.0), boundary="ff ff ff"):
    c = np.asarray(centers, float)[None]
    dims = ("frame", "particle")
    n = c.shape[1]
    return xr.Dataset(
        {
            "x": (dims, c[..., 0]),
            "y": (dims, c[..., 1]),
            "z": (dims, c[..., 2]),
            "radius": (dims, np.asarray(radii, float).reshape(1, n)),
            "box_lo": (("frame", "spatial"), [[box[0]] * 3]),
            "box_hi": (("frame", "spatial"), [[box[1]] * 3]),
        },
        coords={"particle": np.arange(1, n + 1), "frame": [0]},
        attrs={"boundary": boundary},
    )


def brute_force_slice(ds, lo, hi, axis, h):
    """Per-pixel oracle: pixel centre inside the cross-section disc of any sphere."""
    k = "xyz".index(axis)
    u, v = [d for d in range(3) if d != k]
    pos = np.stack([ds[a].values[0] for a in "xyz"], axis=1)
    r = ds.radius.values[0]
    n = int(np.ceil(1.0 / h - 1e-9))
    cu = (np.arange(n) + 0.5) * h
    c = pos[:, k]
    d = np.where(c < lo, lo - c, np.where(c > hi, c - hi, 0.0))
    rho2 = np.where(d < r, r**2 - d**2, -1.0)
    du = cu[None, None, :] - pos[:, u, None, None]
    dv = cu[None, :, None] - pos[:, v, None, None]
    return np.any(du**2 + dv**2 <= rho2[:, None, None], axis=0)


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("axis", ["x", "y", "z"])
def test_slice_image_equals_brute_force(seed, axis):
    rng = np.random.default_rng(seed)
    ds = spheres(rng.random((25, 3)), rng.uniform(0.02, 0.15, 25))
    lo = rng.uniform(0.2, 0.6)
    hi = lo + rng.choice([0.0, 0.05, 0.2])
    img = slice_image(ds.isel(frame=0), lo, hi, axis=axis, resolution=0.01)
    np.testing.assert_array_equal(img.values, brute_force_slice(ds, lo, hi, axis, 0.01))


def test_slice_image_coordinates_and_orientation():
    ds = spheres([[0.2, 0.7, 0.5]], [0.1])
    img = slice_image(ds.isel(frame=0), 0.5, 0.5, resolution=0.01)
    assert img.dims == ("y", "x") and img.shape == (100, 100)
    np.testing.assert_allclose(img.x.values[[0, -1]], [0.005, 0.995])
    rows, cols = np.nonzero(img.values)
    assert img.y.values[rows].mean() == pytest.approx(0.7, abs=1e-9)
    assert img.x.values[cols].mean() == pytest.approx(0.2, abs=1e-9)
    side = slice_image(ds.isel(frame=0), 0.2, 0.2, axis="x", resolution=0.01)
    assert side.dims == ("z", "y")


def _random_packing(n=800, r=0.04, seed=0):
    """Non-overlapping equal spheres by random sequential addition (exact value is a sum)."""
    rng = np.random.default_rng(seed)
    pts = np.empty((0, 3))
    while len(pts) < n:
        p = rng.uniform(r, 1 - r, 3)
        if not len(pts) or np.min(np.sum((pts - p) ** 2, axis=1)) >= (2 * r) ** 2:
            pts = np.vstack([pts, p])
    return spheres(pts, np.full(n, r))


def test_area_fraction_converges_to_the_exact_value():
    ds = _random_packing()
    errors = []
    # plane sections of non-overlapping spheres do not overlap, so the exact value is a sum
    # (projections from a thick slab may overlap: those are checked against brute force)
    for lo, hi in [(0.5, 0.5), (0.3, 0.3)]:
        exact = solid_fraction_exact(ds.isel(frame=0), lo, hi, extent=[(0, 1), (0, 1)])
        assert exact > 0.05
        for h in (0.04 / 4, 0.04 / 32):
            got = float(slice_image(ds, lo, hi, resolution=h).mean())
            errors.append(abs(got - exact) / exact)
    coarse, fine = errors[0::2], errors[1::2]
    assert max(fine) < 0.005 and max(coarse) < 0.06
    assert all(f < c for f, c in zip(fine, coarse, strict=True))


def test_periodic_images_are_drawn():
    ds = spheres([[0.02, 0.5, 0.5]], [0.1], boundary="pp pp pp")
    img = slice_image(ds.isel(frame=0), 0.5, 0.5, resolution=0.01).values
    assert img[50, 0] and img[50, -1]  # the disc wraps round the x faces
    walls = spheres([[0.02, 0.5, 0.5]], [0.1])
    assert not slice_image(walls.isel(frame=0), 0.5, 0.5, resolution=0.01).values[50, -1]


def test_voxelize_equals_brute_force_and_packing_fraction():
    rng = np.random.default_rng(1)
    ds = spheres(rng.random((15, 3)), rng.uniform(0.05, 0.2, 15))
    h = 0.02
    vox = voxelize(ds, h).isel(frame=0)
    assert vox.dims == ("z", "y", "x") and vox.shape == (50, 50, 50)
    c = (np.arange(50) + 0.5) * h
    gz, gy, gx = np.meshgrid(c, c, c, indexing="ij")
    pos = np.stack([ds[a].values[0] for a in "xyz"], axis=1)
    r = ds.radius.values[0]
    inside = np.zeros(gx.shape, bool)
    for p, rad in zip(pos, r, strict=True):
        inside |= (gx - p[0]) ** 2 + (gy - p[1]) ** 2 + (gz - p[2]) ** 2 <= rad**2
    np.testing.assert_array_equal(vox.values, inside)
    lattice = cubic_lattice("fcc", cells=2, spacing=1.0)
    assert float(voxelize(lattice, 0.02).mean()) == pytest.approx(
        np.pi / (3 * np.sqrt(2)), abs=0.01
    )


def test_multi_frame_and_lazy():
    ds = make_trajectory(n_particles=40, n_frames=4, seed=0, insert_over_time=True)
    eager = slice_image(ds, 0.004, 0.006, resolution=2e-4)
    assert eager.dims == ("frame", "y", "x") and eager.shape == (4, 50, 50)
    # each frame is imaged on its own (particles move between frames: no monotonic trend)
    for k in range(4):
        np.testing.assert_array_equal(
            eager.values[k],
            slice_image(
                ds.isel(frame=k), 0.004, 0.006, resolution=2e-4, extent=[(0, 0.01), (0, 0.01)]
            ).values,
        )
    assert eager.any()
    with dask.config.set(scheduler=_RaiseOnCompute()):
        # with extent/bounds given nothing is read (the defaults read the first frame's box)
        lazy = slice_image(
            ds.chunk({"frame": 2}), 0.004, 0.006, resolution=2e-4, extent=[(0, 0.01), (0, 0.01)]
        )
        lazy_vox = voxelize(ds.chunk({"frame": 2}), 5e-4, bounds=[(0, 0.01)] * 3)
    assert lazy.chunks is not None and lazy_vox.chunks is not None
    np.testing.assert_array_equal(lazy.values, eager.values)
    np.testing.assert_array_equal(lazy_vox.values, voxelize(ds, 5e-4).values)


def test_bad_arguments():
    ds = spheres([[0.5, 0.5, 0.5]], [0.1]).isel(frame=0)
    with pytest.raises(ValueError, match="lo <= hi"):
        slice_image(ds, 0.6, 0.4)
    with pytest.raises(ValueError, match="resolution"):
        slice_image(ds, 0.4, 0.6, resolution=0)
    with pytest.raises(ValueError, match="axis"):
        slice_image(ds, 0.4, 0.6, axis="w")
    with pytest.raises(KeyError, match="radius"):
        slice_image(ds.drop_vars("radius"), 0.4, 0.6)


@pytest.mark.parametrize("fmt", ["png", "tiff", "bmp"])
def test_write_images_round_trip(tmp_path, fmt):
    from PIL import Image

    ds = spheres([[0.2, 0.8, 0.5], [0.7, 0.3, 0.5]], [0.1, 0.15])
    vox = voxelize(ds, 0.05).isel(frame=0)
    paths = write_images(vox, tmp_path / "stack", prefix="vox", format=fmt)
    assert [p.name for p in paths] == [f"vox_{k:04d}.{fmt}" for k in range(20)]
    assert sorted(p.name for p in (tmp_path / "stack").iterdir()) == [p.name for p in paths]
    back = np.array(Image.open(paths[10]))
    np.testing.assert_array_equal(back[::-1] > 127, vox.values[10])  # first file row = top
    single = write_images(slice_image(ds.isel(frame=0), 0.5, 0.5, resolution=0.05), tmp_path)
    assert len(single) == 1
    with pytest.raises(ValueError, match="format"):
        write_images(vox, tmp_path, format="jpeg")


def test_triclinic_periodic_images_shift_by_the_cell_vectors():
    # a sphere across the y face of a cell tilted by xy = 0.3 reappears shifted by the
    # b vector (xy, ly, 0), not straight across
    ds = spheres([[0.5, 0.98, 0.5]], [0.08], boundary="pp pp pp")
    ds["box_tilt"] = (("frame", "tilt"), [[0.3, 0.0, 0.0]])
    img = slice_image(
        ds.isel(frame=0), 0.5, 0.5, resolution=0.01, extent=[(-0.5, 1.5), (-0.5, 1.5)]
    )
    ys, xs = np.nonzero(img.sel(y=slice(-0.5, 0.5), x=slice(-0.5, 0.9)).values)
    low = img.sel(y=slice(-0.5, 0.5), x=slice(-0.5, 0.9))
    assert float(low.x.values[xs].mean()) == pytest.approx(0.5 - 0.3, abs=1e-9)  # centroid
    assert float(low.y.values[ys].mean()) == pytest.approx(0.98 - 1.0, abs=1e-9)
    assert not bool(img.sel(x=0.5, y=-0.02, method="nearest"))  # nothing straight across
