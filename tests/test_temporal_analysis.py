"""Temporal analysis against known answers: ballistic MSD, exact energy sums, known crossings."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

from granxr.analysis.geometry import SimulationBox
from granxr.analysis.temporal import (
    flow_rate,
    granular_temperature,
    kinetic_energy,
    msd,
    series,
    wall_collisions,
)
from granxr.regions import Plane
from granxr.testing import make_trajectory


def ballistic(n=40, frames=6, boundary="pp pp pp", tilt=None, seed=0, dt=0.01):
    """Straight-line motion in a (possibly triclinic) periodic box, wrapped, with image flags."""
    rng = np.random.default_rng(seed)
    box = SimulationBox.from_lohi([0, 0, 0], [1, 1, 1], tilt, boundary)
    r0 = rng.random((n, 3))
    v = rng.normal(0, 3.0, (n, 3))  # up to ~0.1 box per frame
    t = np.arange(frames) * dt
    true = r0[None] + v[None] * t[:, None, None]
    wrapped = np.stack([box.wrap(p) for p in true])
    frac = np.stack([box.to_fractional(p) for p in true])
    images = np.floor(frac).astype(np.int32)
    images[..., ~np.array(box.periodic)] = 0
    wrapped = np.where(np.array(box.periodic), wrapped, true)
    dims = ("frame", "particle")
    data = {a: (dims, wrapped[..., k], {"units": "m"}) for k, a in enumerate("xyz")}
    data.update({f"i{a}": (dims, images[..., k]) for k, a in enumerate("xyz")})
    data["box_lo"] = (("frame", "spatial"), np.zeros((frames, 3)))
    data["box_hi"] = (("frame", "spatial"), np.ones((frames, 3)))
    if tilt is not None:
        data["box_tilt"] = (("frame", "tilt"), np.tile(tilt, (frames, 1)))
    ds = xr.Dataset(
        data,
        coords={"particle": np.arange(1, n + 1), "frame": np.arange(frames), "time": ("frame", t)},
        attrs={"boundary": boundary},
    )
    expected = (v**2).sum(axis=1).mean() * t**2
    return ds, expected


# -- MSD ---------------------------------------------------------------------------------


@pytest.mark.parametrize("method", ["images", "minimum_image", "auto"])
@pytest.mark.parametrize("tilt", [None, (0.3, -0.2, 0.1)])
def test_msd_of_ballistic_motion_in_periodic_boxes(method, tilt):
    ds, expected = ballistic(tilt=tilt)
    np.testing.assert_allclose(msd(ds, method=method).values, expected, rtol=1e-10, atol=1e-14)


def test_msd_direct_is_wrong_across_periodic_faces_and_right_without_them():
    ds, expected = ballistic()
    assert not np.allclose(msd(ds, method="direct").values, expected)
    free, expected_free = ballistic(boundary="ff ff ff")
    np.testing.assert_allclose(msd(free).values, expected_free, rtol=1e-10, atol=1e-14)
    assert msd(free).attrs["method"] == "direct"


def test_msd_from_a_later_reference_and_without_image_flags():
    ds, _ = ballistic(frames=5)
    ds = ds.drop_vars(["ix", "iy", "iz"])
    m = msd(ds, reference=2)
    assert m.attrs["method"] == "minimum_image"
    assert float(m[2]) == 0.0
    np.testing.assert_allclose(m.values[3], m.values[1], rtol=1e-10)  # |v|^2 dt^2 both ways


def test_msd_with_particles_appearing_and_a_gap():
    ds = make_trajectory(n_particles=30, n_frames=3, seed=1, insert_over_time=True)
    m = msd(ds, reference=0)  # a common reference: only the particles present in it count
    v2 = (ds.vx**2 + ds.vy**2 + ds.vz**2).isel(frame=0)[:10]  # the 10 present at frame 0
    np.testing.assert_allclose(m.values, float(v2.mean()) * ds.time.values**2, rtol=1e-10)
    # a particle absent in frame 2 of 4 drops out of the minimum-image MSD from then on
    ds, _ = ballistic(frames=4)
    gap = ds.copy(deep=True)
    for a in "xyz":
        gap[a][2, 0] = np.nan
    full = msd(ds, method="minimum_image")
    holed = msd(gap, method="minimum_image")
    np.testing.assert_allclose(holed.values[:2], full.values[:2])
    assert np.isfinite(holed.values[3]) and holed.values[3] != full.values[3]


def test_msd_rejects_unknown_method():
    ds, _ = ballistic(frames=2)
    with pytest.raises(ValueError, match="method"):
        msd(ds, method="fft")


# -- kinetic energy and granular temperature ----------------------------------------------


def test_kinetic_energy_exact_sums():
    ds = make_trajectory(n_particles=25, n_frames=3, seed=3, insert_over_time=True)
    ke = kinetic_energy(ds)
    for k in range(3):
        f = ds.isel(frame=k)
        ok = f.x.notnull().values
        m, r = f.mass.values[ok], f.radius.values[ok]
        v2 = (f.vx.values**2 + f.vy.values**2 + f.vz.values**2)[ok]
        w2 = (f.omegax.values**2 + f.omegay.values**2 + f.omegaz.values**2)[ok]
        trans = np.sum(0.5 * m * v2)
        rot = np.sum(0.5 * 0.4 * m * r**2 * w2)
        assert float(ke.translational[k]) == pytest.approx(trans, rel=1e-13)
        assert float(ke.rotational[k]) == pytest.approx(rot, rel=1e-13)
        assert float(ke.total[k]) == pytest.approx(trans + rot, rel=1e-13)
    assert ke.translational.attrs["units"] == "J"


def test_kinetic_energy_from_density_and_without_omega():
    ds = make_trajectory(
        n_particles=5,
        n_frames=1,
        seed=0,
        density=2500.0,
        columns=("x", "y", "z", "vx", "vy", "vz", "radius"),
    )
    ke = kinetic_energy(ds, density=2500.0)
    assert "rotational" not in ke
    full = make_trajectory(n_particles=5, n_frames=1, seed=0, density=2500.0)
    assert float(ke.total[0]) == pytest.approx(float(kinetic_energy(full).translational[0]))
    with pytest.raises(KeyError, match="mass"):
        kinetic_energy(ds)
    with pytest.raises(KeyError, match="omega"):
        kinetic_energy(ds, density=2500.0, rotational=True)


def test_granular_temperature():
    ds = make_trajectory(n_particles=6, n_frames=2, seed=0)
    for c in ("vx", "vy", "vz"):  # a uniformly moving bed is cold
        ds[c] = xr.full_like(ds[c], 0.7)
    np.testing.assert_allclose(granular_temperature(ds).values, 0.0, atol=1e-15)
    ds["vx"] = ds.vx + xr.DataArray(np.array([1.0, -1, 1, -1, 2, -2]), dims="particle")
    np.testing.assert_allclose(granular_temperature(ds).values, (4 + 8) / 6 / 3)
    # mass weighting: heavy particles dominate the fluctuation
    ds["mass"] = xr.full_like(ds.vx, 1.0) * xr.DataArray([1.0, 1, 1, 1, 0, 0], dims="particle")
    np.testing.assert_allclose(granular_temperature(ds, weights="mass").values, 1 / 3)


# -- flow through a plane -----------------------------------------------------------------


def _columns(z, boundary="ff ff ff", box=(0.0, 1.0), mass=None, dt=0.5):
    z = np.asarray(z, dtype=float)
    frames, n = z.shape
    dims = ("frame", "particle")
    ds = xr.Dataset(
        {
            "x": (dims, np.full(z.shape, 0.5)),
            "y": (dims, np.full(z.shape, 0.5)),
            "z": (dims, z),
            "mass": (dims, np.broadcast_to(mass if mass is not None else np.ones(n), z.shape)),
            "radius": (dims, np.full(z.shape, 0.01)),
            "box_lo": (("frame", "spatial"), np.tile([0.0, 0.0, box[0]], (frames, 1))),
            "box_hi": (("frame", "spatial"), np.tile([1.0, 1.0, box[1]], (frames, 1))),
        },
        coords={
            "particle": np.arange(1, n + 1),
            "frame": np.arange(frames),
            "time": ("frame", np.arange(frames) * dt),
            "timestep": ("frame", np.arange(frames) * 100),
        },
        attrs={"boundary": boundary},
    )
    return ds


def test_flow_rate_counts_known_crossings_with_sign_and_mass():
    z = [
        [0.9, 0.2, 0.6, np.nan],
        [0.4, 0.3, 0.6, 0.8],  # particle 1 falls through z = 0.5; particle 4 appears
        [0.3, 0.7, 0.4, 0.2],  # 2 goes up (-1 for a downward normal), 3 and 4 fall
        [0.3, 0.7, np.nan, 0.1],
    ]  # 3 leaves: not a crossing
    ds = _columns(z, mass=np.array([1.0, 2.0, 4.0, 8.0]))
    down = flow_rate(ds, Plane([0, 0, 0.5], [0, 0, -1]))
    np.testing.assert_array_equal(down.number.values, [np.nan, 1.0, 1.0, 0.0])
    np.testing.assert_allclose(down.mass.values[1:], [1.0, 4.0 + 8.0 - 2.0, 0.0])
    np.testing.assert_allclose(down.mass_rate.values[1:], [2.0, 20.0, 0.0])
    up = flow_rate(ds, ([0, 0, 0.5], "z"))
    np.testing.assert_allclose(up.number.values[1:], [-1.0, -1.0, 0.0])
    assert down.mass_rate.attrs["units"] == "kg s-1"


def test_flow_rate_through_a_periodic_face():
    # the box is periodic in z: particle 1 leaves through the top and re-enters at the bottom
    z = [[0.95, 0.45], [0.05, 0.55], [0.15, 0.65]]
    ds = _columns(z, boundary="ff ff pp")
    at_face = flow_rate(ds, Plane([0, 0, 0.0], "z"))
    np.testing.assert_allclose(at_face.number.values[1:], [1.0, 0.0])
    middle = flow_rate(ds, Plane([0, 0, 0.5], "z"))  # the wrap is not a crossing of z = 0.5
    np.testing.assert_allclose(middle.number.values[1:], [1.0, 0.0])
    walls = _columns(z)  # without periodicity the same numbers are a jump, not a crossing
    np.testing.assert_allclose(
        flow_rate(walls, Plane([0, 0, 0.0], "z")).number.values[1:], [0.0, 0.0]
    )


def test_flow_rate_needs_a_clock_and_a_plane():
    ds = _columns([[0.1], [0.9]]).drop_vars(["time"])
    assert flow_rate(ds, Plane([0, 0, 0.5], "z")).number_rate.attrs["units"] == "timestep-1"
    with pytest.raises(TypeError, match="Plane"):
        flow_rate(ds, 0.5)


# -- series and wall collisions -------------------------------------------------------------


def test_series_reductions():
    ds = make_trajectory(n_particles=20, n_frames=4, seed=2, insert_over_time=True)
    np.testing.assert_array_equal(series(ds, "z", "count").values, [5, 10, 15, 20])
    np.testing.assert_allclose(series(ds, "z", "max").values, ds.z.max("particle").values)
    p90 = series(ds, "radius", lambda r: np.percentile(r, 90))
    np.testing.assert_allclose(p90.values[0], np.percentile(ds.radius.values[0, :5], 90))
    np.testing.assert_array_equal(series(ds, "type", "max").values, ds.type.max("particle"))
    assert float(series(ds, "type", "min")[0]) >= 1  # the integer fill value is not a minimum
    with pytest.raises(ValueError, match="reduce"):
        series(ds, "z", "mode")
    with pytest.raises(KeyError):
        series(ds, "nope")


def test_wall_collisions_of_a_bouncing_particle():
    z = [[0.5, 0.5], [0.05, 0.5], [0.3, 0.5], [0.009, 0.5], [0.005, 0.995]]
    ds = _columns(z)
    walls = wall_collisions(ds, zmin=0.0, zmax=1.0)
    np.testing.assert_array_equal(walls.in_contact.sel(wall="zmin").values, [0, 0, 0, 1, 1])
    np.testing.assert_array_equal(walls.collisions.sel(wall="zmin").values[1:], [0, 0, 1, 0])
    np.testing.assert_array_equal(walls.collisions.sel(wall="zmax").values[1:], [0, 0, 0, 1])
    loose = wall_collisions(ds, {"zmin": 0.0}, tolerance=0.05)
    np.testing.assert_array_equal(loose.in_contact.values[:, 0], [0, 1, 0, 1, 1])
    boxed = wall_collisions(ds)  # box faces of the non-periodic dimensions
    assert list(boxed.wall.values) == ["xmin", "xmax", "ymin", "ymax", "zmin", "zmax"]
    np.testing.assert_array_equal(boxed.collisions.sel(wall="zmin").values[1:], [0, 0, 1, 0])
    np.testing.assert_allclose(boxed.collision_rate.sel(wall="zmax").values[1:], [0, 0, 0, 2])
    with pytest.raises(ValueError, match="unknown walls"):
        wall_collisions(ds, floor=0.0)


def _dataarray_reference(ds, weights):
    """kinetic_energy and granular_temperature by DataArray arithmetic (aligned, coordinates
    merged), as they were written before they ran on Variables."""
    m = ds["mass"]
    v2 = ds["vx"] ** 2 + ds["vy"] ** 2 + ds["vz"] ** 2
    trans = (0.5 * m * v2).sum("particle", skipna=True)
    w2 = ds["omegax"] ** 2 + ds["omegay"] ** 2 + ds["omegaz"] ** 2
    rot = (0.5 * (0.4 * m * ds["radius"] ** 2) * w2).sum("particle", skipna=True)
    present = ds["vx"].notnull()
    w = m.where(present) if weights == "mass" else present.astype(float).where(present)
    total = w.sum("particle")
    fluct = 0
    for c in ("vx", "vy", "vz"):
        mean = (ds[c] * w).sum("particle") / total
        fluct = fluct + ((ds[c] - mean) ** 2 * w).sum("particle")
    frame = {k: v for k, v in ds.coords.items() if v.dims == ("frame",)}
    return (
        (trans + 0).assign_coords(frame),
        rot.assign_coords(frame),
        (fluct / (3.0 * total)).assign_coords(frame),
    )


@pytest.mark.parametrize("seed", range(2))
def test_energy_and_temperature_on_variables_equal_dataarray_arithmetic(seed):
    # the two run on Variables (no alignment: the operands share the Dataset's coordinates);
    # values, dims and coordinates must be those of the DataArray arithmetic
    ds = make_trajectory(n_particles=150, n_frames=3, seed=seed, insert_over_time=True)
    ds = ds.assign({f"omega{c}": ds[f"v{c}"] * 50.0 for c in "xyz"})
    for sub in (
        ds,
        ds.isel(frame=2),
        ds.transpose("particle", "frame", ...),
        ds.chunk({"frame": 1}),
    ):
        ke = kinetic_energy(sub)
        trans, rot, _ = _dataarray_reference(sub, None)
        for name, ref in (("translational", trans), ("rotational", rot)):
            got = ke[name].compute()
            np.testing.assert_array_equal(got.values, ref.values)
            assert got.dims == ref.dims and set(got.coords) == set(ref.coords)
            xr.testing.assert_equal(got, ref)  # coordinates' values too
        np.testing.assert_array_equal(ke.total.values, (trans + rot).values)
        assert ke.translational.attrs["long_name"] == "translational kinetic energy"
        only = kinetic_energy(sub, rotational=False)
        assert only.translational.attrs["long_name"] == "translational kinetic energy"
        assert only.total.attrs["long_name"] == "total kinetic energy"
        for weights in (None, "mass"):
            got = granular_temperature(sub, weights=weights).compute()
            ref = _dataarray_reference(sub, weights)[2]
            np.testing.assert_array_equal(got.values, ref.values)
            assert got.dims == ref.dims and set(got.coords) == set(ref.coords)
            xr.testing.assert_equal(got, ref)
