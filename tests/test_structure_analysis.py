"""Structure analysis against known answers: lattices, ideal gases, exact cut-sphere volumes."""

from __future__ import annotations

import dask
import numpy as np
import pytest
import xarray as xr

from granxr import regions
from granxr.analysis import rdf as rdf_module
from granxr.analysis import volumes
from granxr.analysis.structure import (
    angle_of_repose,
    center_of_mass,
    density_profile,
    packing_fraction,
    radius_of_gyration,
    rdf,
)
from granxr.testing import cubic_lattice, make_trajectory


class _RaiseOnCompute:
    """dask scheduler that fails the test if anything is computed."""

    def __call__(self, dsk, keys, **kwargs):
        raise AssertionError("dask computed something that should have stayed lazy")


def raise_if_dask_computes():
    return dask.config.set(scheduler=_RaiseOnCompute())


def gas(n=1000, frames=3, boundary="pp pp pp", tilt=None, seed=1, box=(0, 1, 0, 1, 0, 1)):
    """Uniform random points (an ideal gas) filling the (possibly triclinic) box."""
    ds = make_trajectory(
        n_particles=n,
        n_frames=frames,
        seed=seed,
        box=box,
        boundary=boundary,
        tilt=tilt,
        columns=("x", "y", "z", "radius", "type"),
    )
    rng = np.random.default_rng(seed)
    frac = rng.random((frames, n, 3))
    lo = np.array(box[0::2])
    h = np.diag(np.array(box[1::2]) - lo)
    if tilt is not None:
        h[1, 0], h[2, 0], h[2, 1] = tilt
    pos = lo + frac @ h
    for k, a in enumerate("xyz"):
        ds[a] = (("frame", "particle"), pos[..., k], ds[a].attrs)
    return ds


# -- exact cut-sphere volumes ---------------------------------------------------------------

SPHERE = 4.0 / 3.0 * np.pi


@pytest.mark.parametrize(
    ("lo", "hi", "fraction"),
    [
        ((0, -5, -5), (5, 5, 5), 1 / 2),  # half space through the centre
        ((0, 0, -5), (5, 5, 5), 1 / 4),  # quarter
        ((0, 0, 0), (5, 5, 5), 1 / 8),  # octant
        ((-5, -5, -5), (5, 5, 5), 1.0),
        ((2, 2, 2), (5, 5, 5), 0.0),
    ],
)
def test_sphere_box_volume_symmetric_parts(lo, hi, fraction):
    v = volumes.sphere_box_volume(
        np.zeros((1, 3)), np.ones(1), np.array(lo, float), np.array(hi, float)
    )
    assert v[0] == pytest.approx(fraction * SPHERE, rel=1e-13, abs=1e-15)


@pytest.mark.parametrize("d", [0.0, 0.05, 0.3, 0.9, 0.99])
@pytest.mark.parametrize("axis", [0, 1, 2])
def test_sphere_box_volume_caps(d, axis):
    lo = np.full(3, -5.0)
    lo[axis] = d
    cap = np.pi * (1 - d) ** 2 * (3 - (1 - d)) / 3
    v = volumes.sphere_box_volume(np.zeros((1, 3)), np.ones(1), lo, np.full(3, 5.0))
    assert v[0] == pytest.approx(cap, rel=1e-12)


def test_sphere_box_volume_is_additive_over_sub_boxes():
    """Exactness: the 8 sub-boxes of a box share every sphere's volume without loss."""
    rng = np.random.default_rng(3)
    centers = rng.uniform(-0.5, 1.5, (300, 3))
    radius = rng.uniform(0.05, 0.6, 300)
    lo, hi = np.zeros(3), np.ones(3)
    cut = rng.uniform(0.2, 0.8, 3)
    whole = volumes.sphere_box_volume(centers, radius, lo, hi)
    parts = np.zeros_like(whole)
    for corner in np.ndindex(2, 2, 2):
        sub_lo = np.where(corner, cut, lo)
        sub_hi = np.where(corner, hi, cut)
        parts += volumes.sphere_box_volume(centers, radius, sub_lo, sub_hi)
    np.testing.assert_allclose(parts, whole, rtol=1e-11, atol=1e-15)


@pytest.mark.parametrize("seed", range(2))
def test_disc_rectangle_area_shares_terms_bit_for_bit(seed):
    # the rectangle area evaluates the terms its four quadrants share once: the same bits as
    # the sum of the four quadrants, also at the disc's rim, outside it and for rho = 0
    rng = np.random.default_rng(seed)
    shape = (40, 6, 16)
    rho = rng.uniform(0, 1, shape) * rng.choice([0.0, 1.0, 1e-3], shape, p=[0.1, 0.8, 0.1])
    x0, y0 = rng.uniform(-1.5, 0.5, (2, *shape))
    x1, y1 = x0 + rng.uniform(0, 2, shape), y0 + rng.uniform(0, 2, shape)
    x0[0], y1[1], x1[2] = -rho[0], rho[1], 0.0  # on the rim, on a diameter
    q = volumes._disc_quadrant
    ref = q(x1, y1, rho) - q(x0, y1, rho) - q(x1, y0, rho) + q(x0, y0, rho)
    out = volumes._disc_rectangle_area(x0, x1, y0, y1, rho)
    assert out.tobytes() == ref.tobytes()


def test_sphere_box_volume_matches_monte_carlo():
    rng = np.random.default_rng(7)
    pts = rng.uniform(-1, 1, (1_000_000, 3))
    pts = pts[np.einsum("ij,ij->i", pts, pts) < 1]
    lo, hi = np.array([-0.3, -0.5, 0.2]), np.array([0.6, 0.45, 2.0])
    inside = np.all((pts > lo) & (pts < hi), axis=1)
    p = inside.mean()
    exact = volumes.sphere_box_volume(np.zeros((1, 3)), np.ones(1), lo, hi)[0]
    assert exact / SPHERE == pytest.approx(p, abs=4 * np.sqrt(p * (1 - p) / len(pts)))


def test_sphere_cylinder_and_sphere_sphere_closed_forms():
    rc = 0.5  # cylinder through the centre of a unit sphere: sphere minus the two caps beyond
    v = volumes.sphere_cylinder_volume([0.0], [0.0], [1.0], rc, -5, 5)[0]
    assert v == pytest.approx(SPHERE * (1 - (1 - rc**2) ** 1.5), rel=1e-13)
    half = volumes.sphere_cylinder_volume([0.0], [0.0], [1.0], 5.0, 0.0, 5.0)[0]
    assert half == pytest.approx(SPHERE / 2, rel=1e-13)
    # off-axis cylinder: split it in two by a plane and check additivity
    a = volumes.sphere_cylinder_volume([0.1], [0.7], [1.0], 0.5, -5, 0.0)[0]
    b = volumes.sphere_cylinder_volume([0.1], [0.7], [1.0], 0.5, 0.0, 5.0)[0]
    c = volumes.sphere_cylinder_volume([0.1], [0.7], [1.0], 0.5, -5, 5.0)[0]
    assert a + b == pytest.approx(c, rel=1e-12)
    lens = volumes.sphere_sphere_volume(np.zeros((1, 3)), [1.0], [1.0, 0, 0], 1.0)[0]
    assert lens == pytest.approx(5 * np.pi / 12, rel=1e-13)


# -- packing fraction ------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kind", "expected"),
    [("sc", np.pi / 6), ("bcc", np.pi * np.sqrt(3) / 8), ("fcc", np.pi / (3 * np.sqrt(2)))],
)
def test_packing_fraction_of_lattices(kind, expected):
    ds = cubic_lattice(kind, cells=3, spacing=1.0, n_frames=2)
    np.testing.assert_allclose(packing_fraction(ds).values, expected, rtol=1e-12)


def test_packing_fraction_regions_cut_spheres_exactly():
    ds = cubic_lattice("fcc", cells=4, spacing=1.0)
    target = np.pi / (3 * np.sqrt(2))
    # a box of whole unit cells anywhere in a periodic lattice holds exactly the lattice fraction
    box = regions.Box(lo=(0.3, 0.7, 0.1), hi=(2.3, 2.7, 3.1))
    assert float(packing_fraction(ds, box)[0]) == pytest.approx(target, rel=1e-12)
    # across the periodic face: images of spheres must be counted
    box = regions.Box(lo=(-0.6, 0.0, 0.0), hi=(1.4, 2.0, 1.0))
    assert float(packing_fraction(ds, box)[0]) == pytest.approx(target, rel=1e-12)
    slab = regions.Slab("z", 1.37, 2.37)
    assert float(packing_fraction(ds, slab)[0]) == pytest.approx(target, rel=1e-12)
    slab = regions.Slab([0, -1, 0], -2.37, -1.37)  # same slab, normal pointing down
    assert float(packing_fraction(ds, slab)[0]) == pytest.approx(target, rel=1e-12)


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("boundary", ["pp pp fm", "pp ff pp", "fm pp ff", "pp pp pp"])
def test_whole_periods_equal_the_images_cut_at_the_faces(seed, boundary):
    # along a periodic dim the simulation box (or a slab) spans whole, a sphere counts uncut
    # and gets no images: the same solid as imaging it and cutting the images at the faces
    # (the general path, which a Box region of the same extent takes), to the integral's
    # ~1e-14, and in closed form when at most one dim is cut
    from granxr.analysis._frames import periodic_images
    from granxr.analysis.geometry import SimulationBox, periodic_flags

    rng = np.random.default_rng(seed)
    lengths = rng.uniform(0.8, 1.5, 3)
    box = SimulationBox.from_lohi(np.zeros(3), lengths, None, periodic_flags(boundary))
    n = 300
    pos = rng.uniform(-0.1, 1.1, (n, 3)) * lengths  # some outside the box: unwrapped images
    pos[:40] = np.where(rng.random((40, 3)) < 0.5, 0.0, lengths) + rng.normal(0, 0.02, (40, 3))
    rad = rng.uniform(0.02, 0.09, n)
    lo, hi = box.origin, box.origin + box.lengths

    def general(lo, hi):
        p, r = periodic_images(pos, rad, box, lo, hi)
        return float(volumes.sphere_box_volume(p, r, lo, hi).sum())

    solid, volume = volumes.region_solid_volume(pos, rad, "simulation_box", {}, box)
    assert volume == pytest.approx(float(np.prod(lengths)), rel=1e-15)
    assert solid == pytest.approx(general(lo, hi), rel=2e-14)
    cut = [d for d in range(3) if not box.periodic[d]]
    if len(cut) == 1:  # one dim cut: the slab closed form per sphere
        k = cut[0]
        exact = volumes.sphere_slab_volume(pos[:, k], rad, lo[k], hi[k]).sum()
        assert solid == pytest.approx(float(exact), rel=1e-15)
    for axis in range(3):  # slabs along each axis, periodic or not
        a, b = sorted(rng.uniform(0.1, 0.9, 2) * lengths[axis])
        slo, shi = lo.copy(), hi.copy()
        slo[axis], shi[axis] = a, b
        got, vol = volumes.region_solid_volume(
            pos, rad, "slab", {"axis": axis, "lo": a, "hi": b}, box
        )
        assert got == pytest.approx(general(slo, shi), rel=2e-14)
        assert vol == pytest.approx(float(np.prod(shi - slo)), rel=1e-15)


def test_packing_fraction_cylinder_and_sphere_regions():
    # one unit sphere: exact inside volumes over known region volumes
    ds = cubic_lattice("sc", cells=1, spacing=10.0, radius=1.0, boundary="ff ff ff")
    c = ds.x.values[0, 0], ds.y.values[0, 0], ds.z.values[0, 0]
    cyl = regions.Cylinder.from_bounds("z", (c[0], c[1]), 0.5, c[2], c[2] + 3)
    got = float(packing_fraction(ds, cyl)[0])
    expected = SPHERE * (1 - 0.75**1.5) / 2 / (np.pi * 0.25 * 3)
    assert got == pytest.approx(expected, rel=1e-12)
    sph = regions.Sphere((c[0] + 1, c[1], c[2]), 1.0)
    assert float(packing_fraction(ds, sph)[0]) == pytest.approx(
        (5 / 12 * np.pi) / SPHERE, rel=1e-12
    )
    with pytest.raises(TypeError, match="supports"):
        packing_fraction(ds, regions.Plane((0, 0, 0), "z"))
    with pytest.raises(ValueError, match="aligned"):
        packing_fraction(ds, regions.Slab([1, 1, 0], 0, 1))
    # an infinite cylinder through the whole (non-periodic) box holds the whole sphere's core
    infinite = regions.Cylinder((c[0], 0.0, c[2]), 0.5, axis="y")
    expected = SPHERE * (1 - 0.75**1.5) / (np.pi * 0.25 * 10.0)
    assert float(packing_fraction(ds, infinite)[0]) == pytest.approx(expected, rel=1e-12)


def test_packing_fraction_skips_absent_particles_and_is_lazy():
    ds = make_trajectory(n_particles=60, n_frames=4, seed=2, insert_over_time=True)
    eager = packing_fraction(ds)
    for k in range(4):
        f = ds.isel(frame=k)
        ok = f.x.notnull().values
        pos = np.stack([f.x.values[ok], f.y.values[ok], f.z.values[ok]], axis=1)
        inside = volumes.sphere_box_volume(
            pos, f.radius.values[ok], np.zeros(3), np.full(3, 0.01)
        ).sum()
        assert float(eager[k]) == pytest.approx(inside / 1e-6, rel=1e-12)
    assert np.all(eager.values[1:] > eager.values[0])
    lazy_ds = ds.chunk({"frame": 2})
    with raise_if_dask_computes():
        lazy = packing_fraction(lazy_ds)
    assert lazy.chunks is not None
    np.testing.assert_allclose(lazy.compute().values, eager.values)


# -- RDF ------------------------------------------------------------------------------------


def _check_ideal(g, low_bin=4, tol=0.06, mean_tol=0.01):
    mean = g.mean("frame").values[low_bin:]
    assert np.all(np.abs(mean - 1) < tol), mean
    assert abs(mean.mean() - 1) < mean_tol


# (per-bin, mean over bins) tolerances: 5 sigma of the scatter over 20 seeds (std of the mean
# 0.0026 periodic, 0.007 with one wall, 0.014 with walls all round: in a finite box the pair
# count at large r follows the box's global density fluctuations). No bias was seen (< 0.002).
_IDEAL_TOL = {
    "pp pp pp": (0.06, 0.013),
    "ff ff ff": (0.1, 0.072),
    "pp ff pp": (0.06, 0.036),
    "pp pp fm": (0.06, 0.034),
}


@pytest.mark.parametrize("boundary", list(_IDEAL_TOL))
def test_rdf_of_ideal_gas_is_one(boundary):
    ds = gas(boundary=boundary, box=(0, 1, 0, 2, -1, 0))
    tol, mean_tol = _IDEAL_TOL[boundary]
    _check_ideal(rdf(ds, r_max=0.45, bins=9), low_bin=2, tol=tol, mean_tol=mean_tol)


def test_rdf_of_ideal_gas_in_triclinic_box():
    ds = gas(tilt=(0.3, 0.2, -0.25))
    _check_ideal(rdf(ds, r_max=0.3, bins=6), low_bin=1)


def test_rdf_without_edge_correction_would_be_low():
    """The wall correction matters: the plain shell normalisation drops at large r."""
    ds = gas(boundary="ff ff ff")
    g = rdf(ds, r_max=0.45, bins=9).mean("frame")
    edges = g.attrs["r_edges"]
    n = ds.sizes["particle"]
    plain = n * (n - 1) / 2 * 4 / 3 * np.pi * np.diff(edges**3)
    corrected = n * (n - 1) / 2 * np.diff(rdf_module._shell_integral(edges, [1.0, 1.0, 1.0]))
    naive = g.values * corrected / plain
    assert naive[-1] < 0.6 and abs(g.values[-1] - 1) < 0.05


@pytest.mark.parametrize(
    ("kind", "shells"),
    [
        ("sc", [(1.0, 6), (np.sqrt(2), 12), (np.sqrt(3), 8), (2.0, 6)]),
        ("fcc", [(1 / np.sqrt(2), 12), (1.0, 6), (np.sqrt(1.5), 24), (np.sqrt(2), 12)]),
        ("bcc", [(np.sqrt(3) / 2, 8), (1.0, 6), (np.sqrt(2), 12)]),
    ],
)
def test_rdf_of_lattices_peaks_and_coordination(kind, shells):
    ds = cubic_lattice(kind, cells=5, spacing=1.0)
    r_max, bins = 2.205, 147  # bin width 0.015: no shell distance falls on a bin edge
    g = rdf(ds, r_max=r_max, bins=bins).isel(frame=0)
    edges = g.attrs["r_edges"]
    n = ds.sizes["particle"]
    per_particle = g.values * (n - 1) / 125.0 * np.diff(4 / 3 * np.pi * edges**3)
    found = {}
    for k in np.flatnonzero(per_particle > 1e-9):
        found[round(float(g.r[k]), 1)] = found.get(round(float(g.r[k]), 1), 0) + per_particle[k]
    for distance, count in shells:
        k = int(distance / 0.015)
        assert per_particle[k] == pytest.approx(count, rel=1e-9), (distance, found)
    assert sum(per_particle[edges[:-1] <= shells[-1][0]]) == pytest.approx(
        sum(c for _, c in shells), rel=1e-9
    )


def test_partial_rdf_between_types():
    ds = gas(n=1200, frames=3)
    types = np.where(np.arange(1200) % 3 == 0, 1, 2)[None].repeat(3, 0)
    ds["type"] = (("frame", "particle"), types)
    _check_ideal(rdf(ds, r_max=0.3, bins=6, types=(1, 2)), low_bin=1, tol=0.08)
    _check_ideal(rdf(ds, r_max=0.3, bins=6, types=(2, 2)), low_bin=1, tol=0.08)


def test_rdf_lazy_and_with_absent_particles():
    ds = make_trajectory(
        n_particles=300, n_frames=4, seed=4, boundary="pp pp pp", insert_over_time=True
    )
    eager = rdf(ds, r_max=0.002, bins=8)
    with raise_if_dask_computes():
        lazy = rdf(ds.chunk({"frame": 1}), r_max=0.002, bins=8)
    assert lazy.chunks is not None
    np.testing.assert_allclose(lazy.compute().values, eager.values)
    assert eager.dims == ("frame", "r") and "time" in eager.coords


def test_rdf_rejects_bad_arguments():
    ds = gas(n=50, frames=1)
    with pytest.raises(ValueError, match="r_max"):
        rdf(ds, r_max=-1)
    with pytest.raises(ValueError, match="half the periodic"):
        rdf(ds, r_max=0.9)
    with pytest.raises(ValueError, match="orthogonal"):
        rdf(gas(n=50, frames=1, boundary="pp pp ff", tilt=(0.1, 0, 0)), r_max=0.2)
    with pytest.raises(ValueError, match="shortest wall"):
        rdf(gas(n=50, frames=1, boundary="pp pp ff", box=(0, 4, 0, 4, 0, 1)), r_max=1.5)


# -- centre of mass, radius of gyration -------------------------------------------------------


def test_center_of_mass_and_gyration_of_a_cube():
    ds = cubic_lattice("sc", cells=2, spacing=2.0, boundary="ff ff ff")
    np.testing.assert_allclose(center_of_mass(ds, weights=None).values[0], [1.5, 1.5, 1.5])
    assert float(radius_of_gyration(ds, weights="volume")[0]) == pytest.approx(np.sqrt(3))
    ds["mass"] = xr.ones_like(ds.x) * np.array([3.0, 1, 1, 1, 1, 1, 1, 1])
    com = center_of_mass(ds).values[0]
    # the heavy corner (first site, at 0.5) pulls the centre towards it
    np.testing.assert_allclose(com, (6 * 0.5 + 4 * 2.5) / 10)


def test_center_of_mass_unwraps_image_flags():
    ds = (
        cubic_lattice("sc", cells=1, spacing=1.0, boundary="pp pp pp")
        .isel(particle=[0, 0])
        .assign_coords(particle=[1, 2])
    )
    ds["x"] = (("frame", "particle"), [[0.95, 0.05]])
    for a, img in (("ix", [0, 1]), ("iy", [0, 0]), ("iz", [0, 0])):
        ds[a] = (("frame", "particle"), np.array([img], dtype=np.int32))
    # the pair straddles x = 1: its centre is at 1.0, wrapped back into the box [0, 1)
    assert float(center_of_mass(ds, weights=None).sel(spatial="x")[0]) == pytest.approx(0.0)
    assert float(center_of_mass(ds, weights=None, unwrap=False).sel(spatial="x")[0]) == (
        pytest.approx(0.5)
    )


def test_center_of_mass_needs_mass_for_mass_weights():
    ds = cubic_lattice("sc", cells=1)
    with pytest.raises(KeyError, match="mass"):
        center_of_mass(ds)


# -- density profile --------------------------------------------------------------------------


def test_density_profiles_of_a_lattice():
    ds = cubic_lattice("sc", cells=4, spacing=0.5)
    ds["mass"] = xr.full_like(ds.x, 2.0)
    number = density_profile(ds, "x", bins=4)
    np.testing.assert_allclose(number.values, 1 / 0.125)
    mass = density_profile(ds, "x", bins=4, quantity="mass")
    np.testing.assert_allclose(mass.values, 2 / 0.125)
    vf = density_profile(ds, "y", bins=7, quantity="volume_fraction")
    # exact slab split: the profile integrates to the packing fraction of the box
    assert float((vf * np.diff(vf.attrs["bin_edges"])).sum() / 2.0) == pytest.approx(
        np.pi / 6, rel=1e-12
    )
    assert vf.dims == ("frame", "y_bin")


@pytest.mark.parametrize("boundary", ["ff ff ff", "pp pp ff"])
def test_volume_fraction_profile_of_a_frame_without_particles(boundary):
    # a frame before the first insertion is all zeros (it raised a casting error)
    ds = make_trajectory(n_particles=30, n_frames=2, seed=1, boundary=boundary)
    ds["x"][0] = np.nan
    vf = density_profile(ds, "x", bins=5, quantity="volume_fraction")
    assert vf.dtype == float
    np.testing.assert_array_equal(vf.values[0], 0.0)
    assert vf.values[1].sum() > 0


def test_density_profile_lazy():
    ds = make_trajectory(n_particles=100, n_frames=4, seed=0, insert_over_time=True)
    eager = density_profile(ds, "z", bins=5, quantity="volume_fraction")
    with raise_if_dask_computes():
        lazy = density_profile(
            ds.chunk({"frame": 2}), "z", bins=5, range=(0, 0.01), quantity="volume_fraction"
        )
    np.testing.assert_allclose(lazy.compute().values, eager.values)


# -- angle of repose --------------------------------------------------------------------------


def _cone(angle, n=40000, seed=0, planar=False):
    rng = np.random.default_rng(seed)
    p = rng.uniform(-1, 1, (n, 3)) * [1, 1, np.tan(np.radians(angle))]
    dist = np.abs(p[:, 0]) if planar else np.hypot(p[:, 0], p[:, 1])
    p = p[(p[:, 2] >= 0) & (p[:, 2] <= (1 - dist) * np.tan(np.radians(angle)))]
    p = p + [0.3, -0.2, 0.0]
    ds = xr.Dataset({a: (("frame", "particle"), p[None, :, k]) for k, a in enumerate("xyz")})
    ds["radius"] = xr.full_like(ds.x, 0.002)
    return ds


@pytest.mark.parametrize("angle", [20.0, 32.0, 40.0])
def test_angle_of_repose_of_cones(angle):
    assert float(angle_of_repose(_cone(angle))[0]) == pytest.approx(angle, abs=1.0)


def test_angle_of_repose_of_a_planar_heap():
    got = float(angle_of_repose(_cone(28.0, planar=True), kind="planar", along="x")[0])
    assert got == pytest.approx(28.0, abs=1.0)
    with pytest.raises(ValueError, match="kind"):
        angle_of_repose(_cone(28.0), kind="round")


def test_packing_fraction_counts_triclinic_periodic_images():
    """A sphere across the face of a tilted periodic cell shows up shifted by the cell vector."""
    tilt = (0.3, 0.2, -0.1)
    ds = gas(n=1, frames=1, tilt=tilt)
    center = np.array([0.04, 0.5, 0.5])
    for k, a in enumerate("xyz"):
        ds[a] = (("frame", "particle"), [[center[k]]])
    ds["radius"] = (("frame", "particle"), [[0.1]])
    a_vec = np.array([1.0, 0.0, 0.0])
    image = center + a_vec
    whole = regions.Box(image - 0.15, image + 0.15)  # holds the image only
    assert float(packing_fraction(ds, whole)[0]) * 0.3**3 == pytest.approx(
        SPHERE * 0.1**3, rel=1e-12
    )
    # straddling the face x = 0 (and its image x = 1): both pieces count
    cut = regions.Box((-0.05, 0.3, 0.3), (0.05, 0.7, 0.7))
    pieces = sum(
        volumes.sphere_box_volume(p[None], np.array([0.1]), np.array(cut.lo), np.array(cut.hi))[0]
        for p in (center, center - a_vec)
    )
    assert float(packing_fraction(ds, cut)[0]) * 0.1 * 0.4 * 0.4 == pytest.approx(pieces, rel=1e-12)
    # the b and c vectors carry the tilt: an image across the y face moves by (xy, ly, 0)
    near_y = center.copy()
    near_y[1] = 0.97
    for k, a in enumerate("xyz"):
        ds[a] = (("frame", "particle"), [[near_y[k]]])
    shifted = near_y - np.array([tilt[0], 1.0, 0.0])
    box_b = regions.Box(shifted - 0.15, shifted + 0.15)
    expected = volumes.sphere_box_volume(
        shifted[None], np.array([0.1]), np.array(box_b.lo), np.array(box_b.hi)
    )[0]
    assert float(packing_fraction(ds, box_b)[0]) * 0.3**3 == pytest.approx(expected, rel=1e-12)


def test_slab_split_equals_the_dense_sum_and_one_axis_cuts_use_the_cap_formula():
    rng = np.random.default_rng(11)
    c = rng.uniform(-0.2, 1.2, 500)
    r = rng.uniform(0.01, 0.3, 500)
    edges = np.sort(np.concatenate([[0.0, 1.0], rng.uniform(0, 1, 9)]))
    dense = volumes.sphere_slab_volume(
        c[:, None], r[:, None], edges[None, :-1], edges[None, 1:]
    ).sum(axis=0)
    np.testing.assert_allclose(
        volumes.sphere_slab_split(c, r, edges), dense, rtol=1e-12, atol=1e-15
    )
    # the one-axis shortcut of the box volume agrees with the integral it replaces
    centers = np.array([[0.5, 0.5, 0.95], [0.5, 0.95, 0.95]])
    lo, hi = np.zeros(3), np.ones(3)
    got = volumes.sphere_box_volume(centers, np.array([0.1, 0.1]), lo, hi)
    cap_out = np.pi * 0.05**2 * (3 * 0.1 - 0.05) / 3
    assert got[0] == pytest.approx(SPHERE * 0.1**3 - cap_out, rel=1e-13)
    # the two-axis case (integrated) loses the two caps but gets back their common corner
    assert SPHERE * 0.1**3 - 2 * cap_out < got[1] < SPHERE * 0.1**3 - cap_out


@pytest.mark.parametrize("seed", range(2))
def test_particle_sum_is_xarrays_sum_bit_for_bit(seed):
    # fr.particle_sum runs xarray's own NaN-skipping sum without its dispatch: same bits,
    # dims and dtype (NaN, all-NaN rows, particle first or last, float32, 1-D)
    from granxr.analysis import _frames

    rng = np.random.default_rng(seed)
    data = rng.normal(size=(4, 301)) * 10.0 ** rng.integers(-8, 8, (4, 301))
    data[rng.random(data.shape) < 0.2] = np.nan
    data[2] = np.nan
    for var in (
        xr.Variable(("frame", "particle"), data),
        xr.Variable(("particle", "frame"), data.T.copy()),
        xr.Variable(("frame", "particle"), data.astype(np.float32)),
        xr.Variable(("particle",), data[0]),
    ):
        got, ref = _frames.particle_sum(var), var.sum("particle")
        assert got.dims == ref.dims and got.dtype == ref.dtype and got.attrs == ref.attrs
        assert got.values.tobytes() == ref.values.tobytes()


@pytest.mark.parametrize("seed", range(2))
def test_gyration_of_unwrapped_positions_has_only_its_own_attrs(seed):
    # the image flags' attrs ("absent particles hold the fill value ...") do not leak onto it
    ds = make_trajectory(n_particles=60, n_frames=2, seed=seed, boundary="pp pp ff")
    for weights in ("mass", None):
        rg = radius_of_gyration(ds, weights=weights)
        assert rg.attrs == {"long_name": "radius of gyration", "units": "m"}


@pytest.mark.parametrize("seed", range(2))
def test_centre_and_gyration_on_variables_equal_dataarray_arithmetic(seed):
    # both run on Variables (the operands share the Dataset's coordinates): values, dims and
    # coordinates must be those of the DataArray arithmetic they replaced
    ds = make_trajectory(n_particles=150, n_frames=3, seed=seed, insert_over_time=True)
    for sub in (ds, ds.isel(frame=1), ds.transpose("particle", ...), ds.chunk({"frame": 1})):
        for weights in ("mass", None):
            w = sub["mass"].where(sub.x.notnull()) if weights else sub.x.notnull() * 1.0
            w = w.where(sub.x.notnull())
            pos = [sub[c] for c in "xyz"]
            parts = [(p * w).sum("particle") / w.sum("particle") for p in pos]
            ref = xr.concat(parts, dim="spatial").assign_coords(spatial=list("xyz"))
            ref = ref.transpose(*[d for d in ref.dims if d != "spatial"], "spatial")
            got = center_of_mass(sub, weights=weights, unwrap=False).compute()
            xr.testing.assert_equal(got, ref)
            np.testing.assert_array_equal(got.values, ref.values)
            sq = sum(((p - c) ** 2 * w).sum("particle") for p, c in zip(pos, parts, strict=True))
            ref_rg = np.sqrt(sq / w.sum("particle"))
            got_rg = radius_of_gyration(sub, weights=weights, unwrap=False).compute()
            xr.testing.assert_equal(got_rg, ref_rg)
            np.testing.assert_array_equal(got_rg.values, ref_rg.values)
