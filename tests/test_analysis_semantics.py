"""Analyses a PyGran user can trust (issue 18): selections keep their neighbours, MSD with
late insertion, contact results on the trajectory's frames, mass-less centres of mass, and the
RDF of a bed that fills part of its box. Real LIGGGHTS data: ``tests/data/traj/periodic_bed``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import xarray as xr

import granxr
from granxr.analysis import neighbors as nb
from granxr.analysis.select import parent_of, select
from granxr.regions import Box

BED = "traj/periodic_bed/dump.periodic_bed"
# a column through the middle of the bed, cut by the periodic faces in y only
COLUMN = Box([-0.005, -0.01, 0.0], [0.005, 0.01, 0.04])


@pytest.fixture(scope="module")
def bed():
    return granxr.open_trajectory(Path(__file__).parent / "data" / BED).load()


def _brute_contacts(frame: xr.Dataset) -> set[tuple[int, int]]:
    """Touching pairs (ids) by O(N^2) minimum image over the periodic x and y."""
    ok = frame.x.notnull().values
    ids = frame.particle.values[ok]
    pos = np.stack([frame[a].values[ok] for a in "xyz"], axis=1)
    rad = frame.radius.values[ok]
    length = (frame.box_hi - frame.box_lo).values
    d = pos[None, :, :] - pos[:, None, :]
    for k in (0, 1):  # boundary "pp pp fm"
        d[..., k] -= length[k] * np.round(d[..., k] / length[k])
    dist = np.sqrt((d**2).sum(-1))
    touch = dist < rad[:, None] + rad[None, :]
    a, b = np.nonzero(np.triu(touch, 1))
    return {(int(ids[p]), int(ids[q])) for p, q in zip(a, b, strict=True)}


def _count(pairs, ids) -> dict[int, int]:
    out = dict.fromkeys(ids, 0)
    for i, j in pairs:
        for p in (i, j):
            if p in out:
                out[p] += 1
    return out


# -- 1. neighbours of a selection --------------------------------------------------------


def test_selection_coordination_counts_neighbours_outside_it(bed):
    sel = bed.gran.select(COLUMN)
    assert parent_of(sel) is bed and parent_of(sel.isel(frame=-1)) is bed
    last = bed.isel(frame=-1)
    pairs = _brute_contacts(last)
    inside = sel.particle.values[sel.x.isel(frame=-1).notnull().values]
    want = _count(pairs, inside.tolist())
    z = sel.gran.coordination().isel(frame=-1)
    got = z.sel(particle=inside).values
    np.testing.assert_array_equal(got, [want[int(p)] for p in inside])
    assert int(z.notnull().sum()) == len(inside)  # reported for the selection only
    # the true mean is what the whole bed gives its column particles, not the in-column count
    only = sel.gran.coordination(among="selection").isel(frame=-1)
    want_only = _count(
        {p for p in pairs if p[0] in set(inside) and p[1] in set(inside)}, inside.tolist()
    )
    np.testing.assert_array_equal(
        only.sel(particle=inside).values, [want_only[int(p)] for p in inside]
    )
    assert float(only.mean()) < 0.95 * float(z.mean())
    # the last frame on its own, an explicit parent, and a selection of a selection agree
    np.testing.assert_array_equal(sel.isel(frame=-1).gran.coordination().values, z.values)
    np.testing.assert_array_equal(sel.gran.coordination(among=bed).isel(frame=-1).values, z.values)
    twice = select(sel, "z < 0.01")
    assert parent_of(twice) is bed
    low = twice.x.isel(frame=-1).notnull().values
    np.testing.assert_array_equal(
        twice.gran.coordination().isel(frame=-1).values[low], z.values[low]
    )


def test_selection_contacts_keep_pairs_with_one_end_inside(bed):
    sel = bed.gran.select(COLUMN, drop=True)
    c = sel.gran.contacts()
    last = bed.isel(frame=-1)
    inside = set(sel.particle.values[sel.x.isel(frame=-1).notnull().values].tolist())
    want = {p for p in _brute_contacts(last) if p[0] in inside or p[1] in inside}
    frame = c.frame.values == bed.frame.values[-1]
    got = set(zip(c.i.values[frame].tolist(), c.j.values[frame].tolist(), strict=True))
    assert got == want
    assert int(c.ncontacts.isel(step=-1)) == len(want)
    assert int(c.ncontacts.sum()) == c.sizes["contact"]
    ov = sel.gran.overlaps(among="selection")
    last_ov = ov.frame.values == bed.frame.values[-1]
    both = set(zip(ov.i.values[last_ov].tolist(), ov.j.values[last_ov].tolist(), strict=True))
    assert both == {p for p in want if p[0] in inside and p[1] in inside} != want


def test_among_checks_its_argument(bed):
    sel = bed.gran.select(COLUMN)
    with pytest.raises(ValueError, match="among must be"):
        sel.gran.coordination(among="everything")
    with pytest.raises(ValueError, match="frames"):
        sel.gran.coordination(among=bed.isel(frame=[1, 2]))
    with pytest.raises(ValueError, match="particles"):
        sel.gran.coordination(among=bed.isel(particle=slice(0, 10)))


# -- 2. MSD when particles are inserted after frame 0 --------------------------------------


def test_msd_of_a_bed_whose_first_frame_is_empty(bed):
    assert int(bed.natoms[0]) == 0  # LIGGGHTS wrote step 0 before the insertion
    m = bed.gran.msd()
    assert np.isnan(m.values[0]) and m.values[1] == 0.0
    # brute force: unwrapped with the image flags, from frame 1 (where every grain appears)
    length = (bed.box_hi - bed.box_lo).values[1]
    pos = np.stack(
        [
            bed[a].values + (bed[f"i{a}"].values * length[k] if k < 2 else 0)
            for k, a in enumerate("xyz")
        ],
        axis=-1,
    )
    want = ((pos[1:] - pos[1]) ** 2).sum(-1).mean(-1)
    np.testing.assert_allclose(m.values[1:], want, rtol=1e-12)
    assert m.values[-1] > 1e-6  # the grains fell: not an empty answer
    with pytest.warns(RuntimeWarning, match="reference frame 0.*empty"):
        m0 = bed.gran.msd(reference=0)
    assert np.isnan(m0.values).all()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_msd_measures_each_particle_from_its_first_frame(seed):
    ds = granxr.testing.make_trajectory(
        n_particles=30, n_frames=4, seed=seed, insert_over_time=True
    )  # straight lines
    present = ds.x.notnull().values
    first = present.argmax(axis=0)
    t = ds.time.values
    v2 = (ds.vx**2 + ds.vy**2 + ds.vz**2).values
    want = [np.mean((v2[k] * (t[k] - t[first]) ** 2)[present[k]]) for k in range(4)]
    np.testing.assert_allclose(
        granxr.analysis.temporal.msd(ds).values, want, rtol=1e-10, atol=1e-18
    )
    late = granxr.analysis.temporal.msd(ds, reference=1)
    assert late.values[1] == 0.0 and late.values[0] > 0  # backwards to frame 0 too
    with pytest.raises(ValueError, match="reference"):
        granxr.analysis.temporal.msd(ds, reference=4)


# -- 4. centre of mass and gyration without a mass column, inside the periodic box --------


def test_center_of_mass_without_mass_column(bed):
    from granxr.errors import MissingVariableError

    assert "mass" not in bed
    with pytest.raises(MissingVariableError, match="weights='volume'.*weights='number'") as err:
        bed.gran.center_of_mass()
    assert "periodic_bed" in str(err.value)
    with pytest.raises(MissingVariableError, match="weights='volume'"):
        bed.gran.radius_of_gyration()
    # mass from a density variable and the radius: two densities, weighted by hand
    rho = xr.where(bed.radius > 1.1e-3, 7800.0, 2500.0).where(bed.x.notnull())
    heavy = bed.assign(density=rho)
    m = (rho * 4 / 3 * np.pi * bed.radius**3).values[-1]
    ok = np.isfinite(m)
    z_want = np.sum(m[ok] * bed.z.values[-1][ok]) / np.sum(m[ok])
    com = heavy.gran.center_of_mass().isel(frame=-1)
    np.testing.assert_allclose(float(com.sel(spatial="z")), z_want, rtol=1e-12)
    uniform = bed.assign(density=bed.radius * 0 + 2500.0)
    np.testing.assert_allclose(
        uniform.gran.center_of_mass().values[1:],
        bed.gran.center_of_mass(weights="volume").values[1:],
        rtol=1e-12,
    )
    rg = uniform.gran.radius_of_gyration()
    np.testing.assert_allclose(
        rg.values[1:], bed.gran.radius_of_gyration(weights="volume").values[1:], rtol=1e-12
    )


def test_unwrapped_center_of_mass_lies_in_the_periodic_box(bed):
    lo, hi = bed.box_lo.values[-1], bed.box_hi.values[-1]
    length = hi - lo
    com = bed.gran.center_of_mass(weights="volume").values[1:]
    assert np.all((com[:, :2] >= lo[:2]) & (com[:, :2] < hi[:2]))
    # brute force: volume-weighted mean of the unwrapped positions, wrapped back along x and y
    w = (bed.radius**3).values[1:]
    for k, a in enumerate("xy"):
        unwrapped = (bed[a] + bed[f"i{a}"] * length[k]).values[1:]
        mean = np.sum(w * unwrapped, axis=1) / np.sum(w, axis=1)
        np.testing.assert_allclose(
            com[:, k], lo[k] + np.mod(mean - lo[k], length[k]), rtol=0, atol=1e-15
        )


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_center_of_mass_of_grains_many_images_away(seed):
    ds = granxr.testing.make_trajectory(n_particles=40, n_frames=2, seed=seed, boundary="pp pp pp")
    far = ds.assign(ix=ds.ix + 7, iy=ds.iy - 3)  # every grain 7 and -3 boxes further away
    com = far.gran.center_of_mass(weights="volume")
    near = ds.gran.center_of_mass(weights="volume")
    np.testing.assert_allclose(com.values, near.values, rtol=0, atol=1e-15)
    lo, hi = ds.box_lo.values, ds.box_hi.values
    assert np.all((com.values >= lo) & (com.values < hi))


# -- 6. RDF of a bed that fills part of its box ---------------------------------------------

BED_CORE = Box([-0.01, -0.01, 0.0], [0.01, 0.01, 0.015])  # below the bed's rough top (18 mm)


def test_rdf_of_a_partly_filled_box_is_normalised_by_the_region(bed):
    from granxr.analysis.rdf import _shell_integral

    last = bed.isel(frame=-1)
    edges = np.linspace(0, 0.008, 17)
    over_box = last.gran.rdf(r_max=0.008, bins=16)
    g = last.gran.rdf(r_max=0.008, bins=16, region=BED_CORE)
    far = slice(0.005, None)  # 2.5 to 4 diameters: the structure has faded
    assert float(over_box.sel(r=far).mean()) > 2.0  # the box is mostly empty
    assert abs(float(g.sel(r=far).mean()) - 1.0) < 0.1
    # brute force: pairs of centres inside the region, minimum image in x and y, normalised by
    # the region's density with its floor and ceiling as walls (x and y span the periodic box)
    inside = (last.z <= 0.015).values & last.x.notnull().values
    pos = np.stack([last[a].values[inside] for a in "xyz"], axis=1)
    d = pos[None] - pos[:, None]
    d[..., :2] -= 0.02 * np.round(d[..., :2] / 0.02)
    dist = np.sqrt((d**2).sum(-1))[np.triu_indices(len(pos), 1)]
    counts = np.histogram(dist, bins=edges)[0]
    n = len(pos)
    volume = 0.02 * 0.02 * 0.015
    expected = n * (n - 1) / 2 / volume * np.diff(_shell_integral(edges, [0.015]))
    np.testing.assert_allclose(g.values, counts / expected, rtol=1e-12)
    # volume= alone sets the density's volume and keeps the box's edge correction
    v = last.gran.rdf(r_max=0.008, bins=16, volume=0.02 * 0.02 * 0.018)
    np.testing.assert_allclose(v.values, over_box.values * 0.018 / 0.04, rtol=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("boundary", ["ff ff ff", "pp pp ff"])
def test_ideal_gas_in_part_of_a_box_gives_one_over_the_region(seed, boundary):
    rng = np.random.default_rng(seed)
    lo, hi = np.array([0.0, 0.0, 0.0]), np.array([1.0, 1.0, 0.3])
    if boundary == "ff ff ff":
        lo, hi = np.array([0.1, 0.2, 0.0]), np.array([0.7, 0.9, 0.3])
    p = rng.uniform(lo, hi, (1, 3000, 3))
    gas = xr.Dataset(
        {k: (("frame", "particle"), p[..., i]) for i, k in enumerate("xyz")},
        coords={
            "box_lo": (("frame", "spatial"), [[0.0, 0, 0]]),
            "box_hi": (("frame", "spatial"), [[1.0, 1, 1]]),
        },
        attrs={"boundary": boundary},
    )
    g = granxr.analysis.rdf.rdf(gas, r_max=0.15, bins=5, region=Box(lo, hi))
    np.testing.assert_allclose(g.values, 1.0, atol=0.08)
    assert g.attrs["normalisation"].startswith("region")


def test_rdf_region_and_volume_are_checked(bed):
    from granxr.regions import Sphere

    last = bed.isel(frame=-1)
    with pytest.raises(ValueError, match="Box or Slab"):
        last.gran.rdf(r_max=0.005, region=Sphere([0, 0, 0.01], 0.005))
    with pytest.raises(ValueError, match="not both"):
        last.gran.rdf(r_max=0.005, region=BED_CORE, volume=1e-6)
    with pytest.raises(ValueError, match="volume"):
        last.gran.rdf(r_max=0.005, volume=-1.0)
    with pytest.raises(ValueError, match="outside the box"):
        last.gran.rdf(r_max=0.005, region=Box([0.5, 0.5, 0.5], [0.6, 0.6, 0.6]))


# -- 3. contact results on the trajectory's frames -----------------------------------------


def test_contact_counts_per_frame_keep_empty_frames(bed):
    ov = bed.gran.overlaps()
    assert 0 not in set(ov.frame.values.tolist())  # frame 0 has no atoms, so no contacts
    assert sorted(int(k) for k in ov.groupby("frame").groups) == [1, 2, 3, 4, 5]
    n = nb.count_per_frame(ov)
    assert n.dims == ("frame",) and n.frame.values.tolist() == bed.frame.values.tolist()
    z = bed.gran.coordination().sum("particle")  # each contact counted at both ends
    np.testing.assert_array_equal(2 * n.values, z.values)
    with_steps = nb.count_per_frame(bed.gran.contacts(), bed)
    xr.testing.assert_equal(n, with_steps.reset_coords(drop=True))
    assert with_steps.timestep.values.tolist() == bed.timestep.values.tolist()
    # a subset of frames, and the contacts Dataset's own per-step table agree
    sub = bed.isel(frame=[0, 3, 5])
    c = sub.gran.contacts()
    m = nb.count_per_frame(c)
    assert m.frame.values.tolist() == [0, 3, 5]
    np.testing.assert_array_equal(m.values, c.ncontacts.values)
    assert m.values[0] == 0
    with pytest.raises(ValueError, match="not among frames"):
        nb.count_per_frame(c, frames=[0, 1])
