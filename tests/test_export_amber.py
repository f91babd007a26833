"""AMBER NetCDF export: strict header, units, compact layout, and what OVITO and
MDAnalysis actually read from the files."""

from __future__ import annotations

import dask.array as dsa
import netCDF4
import numpy as np
import pytest
import xarray as xr

from granxr.errors import ExportError
from granxr.io.export.amber import write_amber
from granxr.testing import make_trajectory

ANGSTROM = 1e10  # per metre
NC_FILL_F4 = netCDF4.default_fillvals["f4"]


@pytest.fixture
def growing():
    # particles appear over time: 13, 25, 38, 50 per frame
    return make_trajectory(n_particles=50, n_frames=4, seed=3, insert_over_time=True)


def _present(ds, k):
    """ids and positions (Å) of the particles that exist in frame k, sorted by id."""
    fr = ds.isel(frame=k)
    keep = np.isfinite(fr.x.values)
    ids = fr.particle.values[keep]
    pos = np.stack([fr[c].values[keep] for c in "xyz"], axis=1) * ANGSTROM
    return ids, pos


def test_header_is_strict_amber(tmp_path, growing):
    out = write_amber(growing, tmp_path / "t.nc", progress=False)
    with netCDF4.Dataset(out) as f:
        assert f.data_model == "NETCDF3_64BIT_OFFSET"
        assert f.Conventions == "AMBER"
        assert f.ConventionVersion == "1.0"
        assert f.program == "granxr" and f.programVersion
        assert f.dimensions["frame"].isunlimited()
        assert {
            d: len(f.dimensions[d])
            for d in ("atom", "spatial", "cell_spatial", "cell_angular", "label")
        } == {
            "atom": 50,
            "spatial": 3,
            "cell_spatial": 3,
            "cell_angular": 3,
            "label": 5,
        }
        assert f["coordinates"].dimensions == ("frame", "atom", "spatial")
        assert f["coordinates"].units == "angstrom"
        assert f["velocities"].units == "angstrom/picosecond"
        assert f["forces"].units == "kilocalorie/mole/angstrom"
        assert f["cell_lengths"].units == "angstrom" and f["cell_angles"].units == "degree"
        assert f["time"].units == "picosecond"
        assert f["radius"].units == "angstrom"
        assert f["mass"].units == "kg"  # not a length/time unit: kept
        assert b"".join(f["spatial"][:].tolist()) == b"xyz"
        assert [b"".join(r).strip() for r in f["cell_angular"][:].tolist()] == [
            b"alpha",
            b"beta",
            b"gamma",
        ]


def test_compact_layout_and_unit_conversion(tmp_path, growing):
    out = write_amber(growing, tmp_path / "t.nc", progress=False, float_type="float64")
    with netCDF4.Dataset(out) as f:
        f.set_auto_mask(False)
        assert f["natoms"][:].tolist() == growing.natoms.values.tolist()
        np.testing.assert_allclose(f["time"][:], growing.time.values * 1e12)
        assert f["timestep"][:].tolist() == growing.timestep.values.tolist()
        for k in range(4):
            ids, pos = _present(growing, k)
            n = ids.size
            assert f["id"][k, :n].tolist() == ids.tolist()
            assert (f["id"][k, n:] == netCDF4.default_fillvals["i4"]).all()
            np.testing.assert_allclose(f["coordinates"][k, :n], pos, rtol=1e-12)
            assert (f["coordinates"][k, n:] == netCDF4.default_fillvals["f8"]).all()
            fr = growing.isel(frame=k).sel(particle=ids)
            np.testing.assert_allclose(f["velocities"][k, :n, 0], fr.vx.values * 1e-2, rtol=1e-12)
            # 1 N = 1 J/m = N_A / 4184 kcal/mol per 1e10 Angstrom
            np.testing.assert_allclose(
                f["forces"][k, :n, 2], fr.fz.values * 6.02214076e23 / 4184 / 1e10, rtol=1e-12
            )
            np.testing.assert_allclose(f["radius"][k, :n], fr.radius.values * ANGSTROM, rtol=1e-12)
            assert f["type"][k, :n].tolist() == fr.type.values.tolist()
            assert f["image"][k, :n].tolist() == np.stack([fr.ix, fr.iy, fr.iz], 1).tolist()
        np.testing.assert_allclose(f["cell_origin"][0], growing.box_lo.values[0] * ANGSTROM)
        np.testing.assert_allclose(f["cell_lengths"][0], [1e8, 1e8, 1e8])
        np.testing.assert_allclose(f["cell_angles"][0], [90, 90, 90])


def test_other_unit_system_gives_the_same_file(tmp_path, growing):
    micro = growing.copy()
    for name in ("x", "y", "z", "radius", "box_lo", "box_hi"):
        micro[name] = growing[name] * 1e6
        micro[name].attrs = {**growing[name].attrs, "units": "um"}
    for name in ("vx", "vy", "vz"):
        micro[name] = growing[name] * 1.0  # um/us == m/s
        micro[name].attrs = {**growing[name].attrs, "units": "um us-1"}
    micro = micro.assign_coords(time=("frame", growing.time.values * 1e6, {"units": "us"}))
    a = write_amber(growing, tmp_path / "si.nc", progress=False, float_type="float64")
    b = write_amber(micro, tmp_path / "micro.nc", progress=False, float_type="float64")
    with netCDF4.Dataset(a) as fa, netCDF4.Dataset(b) as fb:
        for name in ("coordinates", "velocities", "radius", "time", "cell_origin", "cell_lengths"):
            np.testing.assert_allclose(fb[name][:], fa[name][:], rtol=1e-12, err_msg=name)


def test_triclinic_cell_matches_the_lammps_box():
    from granxr.io.export.amber import _box_to_cell

    lo, hi, tilt = np.array([[0.0, 0, 0]]), np.array([[2.0, 3, 4]]), np.array([[0.5, 0.3, -0.2]])
    lengths, angles = _box_to_cell(lo, hi, tilt)
    a, b, c = np.array([2.0, 0, 0]), np.array([0.5, 3, 0]), np.array([0.3, -0.2, 4])
    ang = lambda u, v: np.degrees(np.arccos(u @ v / np.linalg.norm(u) / np.linalg.norm(v)))  # noqa: E731
    np.testing.assert_allclose(lengths[0], [2, np.linalg.norm(b), np.linalg.norm(c)])
    np.testing.assert_allclose(angles[0], [ang(b, c), ang(a, c), ang(a, b)])


def test_dask_input_is_written_chunk_by_chunk(tmp_path, growing):
    blocks = []

    def record(block):
        blocks.append(block.shape)
        return block

    lazy = growing.chunk({"frame": 1})
    lazy["x"] = (
        ("frame", "particle"),
        dsa.map_blocks(record, lazy.x.data, dtype=float, meta=np.empty((0, 0))),
        lazy.x.attrs,
    )
    a = write_amber(lazy, tmp_path / "lazy.nc", progress=False)
    b = write_amber(growing, tmp_path / "eager.nc", progress=False)
    assert blocks and all(s[0] == 1 for s in blocks)  # never more than one frame at once
    assert len(blocks) == growing.sizes["frame"]  # each chunk read once
    with netCDF4.Dataset(a) as fa, netCDF4.Dataset(b) as fb:
        for name in fb.variables:
            np.testing.assert_array_equal(fa[name][:], fb[name][:], err_msg=name)


def test_row_aligned_input_uses_the_id_variable(tmp_path, growing):
    # align="row": particle is a row number and ids are a variable; row order is not id order
    rev = growing.isel(particle=slice(None, None, -1))
    ids = np.where(np.isfinite(rev.x.values), rev.particle.values, -1)
    row = rev.drop_vars("particle").assign(id=(("frame", "particle"), ids))
    row = row.assign_coords(particle=np.arange(rev.sizes["particle"]))
    a = write_amber(row, tmp_path / "row.nc", progress=False)
    b = write_amber(growing, tmp_path / "id.nc", progress=False)
    with netCDF4.Dataset(a) as fa, netCDF4.Dataset(b) as fb:
        for name in ("id", "coordinates", "type", "natoms"):
            np.testing.assert_array_equal(fa[name][:], fb[name][:], err_msg=name)


def test_bad_input(tmp_path, growing):
    with pytest.raises(ExportError, match="positions"):
        write_amber(growing.drop_vars("z"), tmp_path / "a.nc", progress=False)
    with pytest.raises(ExportError, match="not a length"):
        bad = growing.copy()
        bad["x"].attrs["units"] = "kg"
        write_amber(bad, tmp_path / "b.nc", progress=False)
    with pytest.raises(ExportError, match="natoms"):
        write_amber(
            growing.assign_coords(natoms=growing.natoms + 1), tmp_path / "c.nc", progress=False
        )
    assert not list(tmp_path.iterdir())  # nothing left behind


def test_refuses_to_overwrite(tmp_path, growing):
    target = tmp_path / "t.nc"
    target.write_text("keep me")
    with pytest.raises(FileExistsError):
        write_amber(growing, target, progress=False)
    assert target.read_text() == "keep me"
    write_amber(growing, target, progress=False, overwrite=True)
    with netCDF4.Dataset(target) as f:
        assert f.Conventions == "AMBER"


def test_accessor_and_netcdf_dispatch(tmp_path, growing):
    pytest.importorskip("granxr.io.export.netcdf")
    out = growing.gran.to_netcdf(tmp_path / "acc.nc", convention="amber")
    with netCDF4.Dataset(out if out is not None else tmp_path / "acc.nc") as f:
        assert f.Conventions == "AMBER"


# ------------------------------------------------------------------ OVITO


def test_ovito_reads_varying_counts(tmp_path, growing):
    io = pytest.importorskip("ovito.io")
    ds = make_trajectory(
        n_particles=50, n_frames=4, seed=3, insert_over_time=True, tilt=(1e-3, 5e-4, 0)
    )
    out = write_amber(ds, tmp_path / "t.nc", progress=False)
    pipeline = io.import_file(str(out))
    assert pipeline.source.num_frames == 4
    for k in range(4):
        data = pipeline.compute(k)
        ids, pos = _present(ds, k)
        assert data.particles.count == ids.size == int(ds.natoms[k])
        got_ids = np.asarray(data.particles["Particle Identifier"])
        order = np.argsort(got_ids)
        assert got_ids[order].tolist() == ids.tolist()
        np.testing.assert_allclose(np.asarray(data.particles.positions)[order], pos, rtol=1e-6)
        fr = ds.isel(frame=k).sel(particle=ids)
        np.testing.assert_allclose(
            np.asarray(data.particles["Radius"])[order], fr.radius * ANGSTROM, rtol=1e-6
        )
        assert (
            np.asarray(data.particles["Particle Type"])[order].tolist() == fr.type.values.tolist()
        )
        np.testing.assert_allclose(data.attributes["time"], float(ds.time[k]) * 1e12)
        # cell: columns a, b, c, origin; LAMMPS box vectors a=(lx,0,0), b=(xy,ly,0), c=(xz,yz,lz)
        lx, ly, lz = (ds.box_hi[k] - ds.box_lo[k]).values * ANGSTROM
        xy, xz, yz = ds.box_tilt[k].values * ANGSTROM
        expected = np.array([[lx, xy, xz, 0], [0, ly, yz, 0], [0, 0, lz, 0]])
        expected[:, 3] = ds.box_lo[k].values * ANGSTROM
        np.testing.assert_allclose(np.asarray(data.cell[...]), expected, rtol=1e-9, atol=1e-3)


# --------------------------------------------------------------- MDAnalysis


def test_mdanalysis_reads_fixed_atom_count(tmp_path, growing):
    mda = pytest.importorskip("MDAnalysis")
    out = write_amber(growing, tmp_path / "t.nc", progress=False)
    n_atom = int(growing.natoms.max())
    u = mda.Universe.empty(n_atom, trajectory=False)
    u.load_new(str(out), format="NCDF")
    assert len(u.trajectory) == 4
    assert u.atoms.n_atoms == n_atom  # MDAnalysis sees the full atom dimension in every frame
    for k, ts in enumerate(u.trajectory):
        ids, pos = _present(growing, k)
        np.testing.assert_allclose(ts.positions[: ids.size], pos, rtol=1e-6)
        assert (ts.positions[ids.size :] == NC_FILL_F4).all()  # absent slots: the raw fill value
        np.testing.assert_allclose(ts.time, float(growing.time[k]) * 1e12, rtol=1e-9)
        np.testing.assert_allclose(ts.dimensions, [1e8, 1e8, 1e8, 90, 90, 90], rtol=1e-6)
        vx = growing.vx.isel(frame=k).sel(particle=ids).values
        np.testing.assert_allclose(ts.velocities[: ids.size, 0], vx * 1e-2, rtol=1e-6)


def test_mdanalysis_with_a_constant_count(tmp_path):
    mda = pytest.importorskip("MDAnalysis")
    ds = make_trajectory(n_particles=20, n_frames=3, seed=5)
    out = write_amber(ds, tmp_path / "t.nc", progress=False)
    u = mda.Universe.empty(20, trajectory=False)
    u.load_new(str(out), format="NCDF")
    for k, ts in enumerate(u.trajectory):
        ids, pos = _present(ds, k)
        np.testing.assert_allclose(ts.positions, pos, rtol=1e-6)
    assert xr.DataArray(u.trajectory.n_frames) == 3


def test_aligned_layout_keeps_atom_identity(tmp_path, growing):
    mda = pytest.importorskip("MDAnalysis")
    # drop some early particles later on, so compact slots would shift
    ds = growing.copy(deep=True)
    for v in ("x", "y", "z"):
        ds[v][3, :5] = np.nan
    ds = ds.assign_coords(natoms=np.isfinite(ds.x).sum("particle"))
    out = write_amber(ds, tmp_path / "a.nc", progress=False, layout="aligned")
    with netCDF4.Dataset(out) as f:
        assert len(f.dimensions["atom"]) == 50
        assert f["natoms"][:].tolist() == ds.natoms.values.tolist()
    u = mda.Universe.empty(50, trajectory=False)
    u.load_new(str(out), format="NCDF")
    for k, ts in enumerate(u.trajectory):
        present = np.isfinite(ds.x.values[k])
        pos = np.stack([ds[c].values[k] for c in "xyz"], 1) * ANGSTROM
        np.testing.assert_allclose(
            ts.positions[present], pos[present], rtol=1e-6
        )  # atom j = id j+1
        assert (ts.positions[~present] == NC_FILL_F4).all()
    with pytest.raises(ExportError, match="layout"):
        write_amber(ds, tmp_path / "b.nc", progress=False, layout="sparse")
