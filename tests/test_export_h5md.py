"""H5MD 1.1 export: layout, exact round trip through granxr, nm-ps units for
MDAnalysis, and files written by other programs."""

from __future__ import annotations

import dask.array as dsa
import h5py
import numpy as np
import pytest
import xarray as xr

from granxr.errors import ExportError, FormatError
from granxr.io.export.h5md import open_h5md, to_h5md
from granxr.testing import make_trajectory


@pytest.fixture
def growing():
    return make_trajectory(
        n_particles=30,
        n_frames=4,
        seed=7,
        insert_over_time=True,
        tilt=(1e-3, 0, 5e-4),
        boundary="pp ff fm",
    )


def test_layout_follows_h5md(tmp_path, growing):
    out = to_h5md(growing, tmp_path / "t.h5md", progress=False, author="tester")
    with h5py.File(out) as f:
        assert f["h5md"].attrs["version"].tolist() == [1, 1]
        assert f["h5md/author"].attrs["name"] == "tester"
        assert f["h5md/creator"].attrs["name"] == "granxr"
        pg = f["particles/all"]
        assert pg["box"].attrs["dimension"] == 3
        assert [b.decode() for b in pg["box"].attrs["boundary"]] == ["periodic", "none", "none"]
        edges = pg["box/edges/value"][()]
        assert edges.shape == (4, 3, 3)  # triclinic: rows are the edge vectors
        np.testing.assert_allclose(edges[0], [[0.01, 0, 0], [1e-3, 0.01, 0], [0, 5e-4, 0.01]])
        np.testing.assert_array_equal(pg["box/offset/value"][()], growing.box_lo.values)
        pos = pg["position/value"]
        assert pos.shape == (4, 30, 3) and np.isnan(pos.fillvalue)
        assert pos.attrs["unit"] == "m"
        assert pg["velocity/value"].attrs["unit"] == "m s-1"
        assert pg["force/value"].attrs["unit"] == "N"
        assert pg["species/value"].dtype == np.int32
        assert pg["image/value"].shape == (4, 30, 3)
        assert pg["omega/value"].attrs["unit"] == "rad s-1"
        ids = pg["id/value"][()]
        assert pg["id/value"].fillvalue == -1
        present = np.isfinite(growing.x.values)
        np.testing.assert_array_equal(ids, np.where(present, growing.particle.values, -1))
        np.testing.assert_array_equal(np.isnan(pos[:, :, 0]), ~present)
        assert pg["position/step"][()].tolist() == growing.timestep.values.tolist()
        np.testing.assert_array_equal(pg["position/time"][()], growing.time.values)
        # one step/time dataset shared by hard links
        assert pg["position/step"].id == pg["velocity/step"].id
        assert f["observables/natoms/value"][()].tolist() == growing.natoms.values.tolist()


def test_exact_round_trip(tmp_path, growing):
    out = to_h5md(growing, tmp_path / "t.h5md", progress=False)
    back = open_h5md(out)
    xr.testing.assert_identical(back, growing)
    for name in growing.variables:
        assert back[name].encoding.get("_FillValue") == growing[name].encoding.get("_FillValue")
        assert back[name].dtype == growing[name].dtype, name


def test_reading_is_lazy(tmp_path, growing):
    out = to_h5md(growing, tmp_path / "t.h5md", progress=False)
    back = open_h5md(out)
    lazy = open_h5md(out, chunks={"frame": 2})
    assert isinstance(lazy.x.data, dsa.Array) and lazy.x.data.chunks[0] == (2, 2)
    out.unlink()  # values are read on access only: now they cannot be
    assert back.sizes == growing.sizes
    with pytest.raises(OSError):
        _ = back.x.values


def test_columns_subset_and_dask_write(tmp_path, growing):
    blocks = []

    def record(block):
        blocks.append(block.shape)
        return block

    lazy = growing.chunk({"frame": 1})
    meta = np.empty((0, 0))
    lazy["x"] = (
        ("frame", "particle"),
        dsa.map_blocks(record, lazy.x.data, meta=meta),
        lazy.x.attrs,
    )
    out = to_h5md(lazy, tmp_path / "t.h5md", progress=False)
    assert len(blocks) == 4 and all(s[0] == 1 for s in blocks)
    sub = open_h5md(out, columns=["x", "y", "z", "radius"])
    assert set(sub.data_vars) == {"x", "y", "z", "radius", "box_lo", "box_hi", "box_tilt"}
    xr.testing.assert_identical(sub.radius, growing.radius)


def test_nm_ps_units(tmp_path, growing):
    out = to_h5md(growing, tmp_path / "nm.h5md", progress=False, units="nm-ps")
    with h5py.File(out) as f:
        pg = f["particles/all"]
        assert pg["position/value"].attrs["unit"] == "nm"
        assert pg["velocity/value"].attrs["unit"] == "nm ps-1"
        assert pg["force/value"].attrs["unit"] == "kJ mol-1 nm-1"
        assert pg["position/time"].attrs["unit"] == "ps"
        np.testing.assert_allclose(pg["position/value"][:, :, 0], growing.x.values * 1e9)
        np.testing.assert_allclose(pg["velocity/value"][:, :, 1], growing.vy.values * 1e-3)
        # 1 N = 1 J/m = 1e-3 kJ * N_A per 1e9 nm
        np.testing.assert_allclose(
            pg["force/value"][:, :, 2], growing.fz.values * 6.02214076e20 / 1e9
        )
    si = open_h5md(out)  # back to SI, with the original unit strings
    xr.testing.assert_allclose(si, growing, rtol=1e-12)
    assert {n: si[n].attrs.get("units") for n in si.variables} == {
        n: growing[n].attrs.get("units") for n in growing.variables
    }
    raw = open_h5md(out, units=None)
    assert raw.x.attrs["units"] == "nm" and raw.attrs["units_system"] == "nm-ps"
    np.testing.assert_allclose(raw.time.values, growing.time.values * 1e12)
    micro = open_h5md(out, units="micro")
    assert micro.x.attrs["units"] == "um"
    np.testing.assert_allclose(micro.x.values, growing.x.values * 1e6, rtol=1e-12)


def test_mdanalysis_reads_nm_ps(tmp_path, growing):
    mda = pytest.importorskip("MDAnalysis")
    out = to_h5md(growing, tmp_path / "nm.h5md", progress=False, units="nm-ps")
    u = mda.Universe.empty(30, trajectory=False)
    u.load_new(str(out), format="H5MD")
    assert len(u.trajectory) == 4
    for k, ts in enumerate(u.trajectory):
        # MDAnalysis converts to its own units: Angstrom and ps; absent particles are NaN
        present = np.isfinite(growing.x.values[k])
        assert np.isnan(ts.positions[~present]).all()
        np.testing.assert_allclose(
            ts.positions[present, 0], growing.x.values[k, present] * 1e10, rtol=1e-6
        )
        np.testing.assert_allclose(
            ts.velocities[present, 2], growing.vz.values[k, present] * 1e-2, rtol=1e-6
        )
        np.testing.assert_allclose(ts.time, growing.time.values[k] * 1e12)
        np.testing.assert_allclose(
            ts.dimensions[:3], [1e8, np.hypot(1e8, 1e7), np.hypot(1e8, 5e6)], rtol=1e-6
        )


def test_mdanalysis_refuses_si_files(tmp_path, growing):
    # documented limitation: MDAnalysis has no metre length unit
    mda = pytest.importorskip("MDAnalysis")
    out = to_h5md(growing, tmp_path / "si.h5md", progress=False)
    u = mda.Universe.empty(30, trajectory=False)
    with pytest.raises(RuntimeError, match="length unit 'm'"):
        u.load_new(str(out), format="H5MD")


def test_reads_mdanalysis_h5md(tmp_path):
    mda = pytest.importorskip("MDAnalysis")
    from MDAnalysis.coordinates.memory import MemoryReader

    u = mda.Universe.empty(5, trajectory=False)
    pos = np.arange(3 * 15, dtype=np.float32).reshape(3, 5, 3)
    box = np.array([[10, 11, 12, 90, 90, 90]] * 3, dtype=np.float32)
    u.load_new(pos, format=MemoryReader, dimensions=box, dt=2.0)
    path = tmp_path / "mda.h5md"
    with mda.Writer(
        str(path), n_atoms=5, lengthunit="nm", timeunit="ps", velocities=False, forces=False
    ) as w:
        for _ in u.trajectory:
            w.write(u)
    ds = open_h5md(path)
    assert ds.x.attrs["units"] == "m" and ds.time.attrs["units"] == "s"
    np.testing.assert_allclose(
        ds.x.values, pos[..., 0] * 1e-10, rtol=1e-6
    )  # MDAnalysis wrote Å as nm
    np.testing.assert_allclose(ds.time.values, [0, 2e-12, 4e-12])
    np.testing.assert_allclose(ds.box_hi.values - ds.box_lo.values, box[:, :3] * 1e-10, rtol=1e-6)
    assert ds.particle.values.tolist() == [1, 2, 3, 4, 5]


def test_reads_compact_foreign_layout(tmp_path):
    # another program's file: ids move between slots and particles come and go
    path = tmp_path / "compact.h5md"
    ids = np.array([[5, 9, -1], [9, 2, 5]])
    x = np.array([[0.5, 0.9, np.nan], [1.9, 1.2, 1.5]])
    with h5py.File(path, "w") as f:
        f.create_group("h5md").attrs["version"] = [1, 1]
        pg = f.create_group("particles/all")
        pg.create_group("box").attrs["dimension"] = 3
        pos = pg.create_group("position")
        pos["step"] = np.array([0, 10])
        pos.create_dataset("value", data=np.stack([x, x, x], -1)).attrs["unit"] = "cm"
        idg = pg.create_group("id")
        idg["step"] = pos["step"]
        idg.create_dataset("value", data=ids, fillvalue=-1)
    ds = open_h5md(path)
    assert ds.particle.values.tolist() == [2, 5, 9]
    np.testing.assert_allclose(ds.x.values, [[np.nan, 0.005, 0.009], [0.012, 0.015, 0.019]])
    assert ds.timestep.values.tolist() == [0, 10]


def test_bad_input(tmp_path, growing):
    with pytest.raises(ExportError, match="positions"):
        to_h5md(growing.drop_vars("x"), tmp_path / "a.h5md", progress=False)
    with pytest.raises(ExportError, match="units"):
        to_h5md(growing, tmp_path / "b.h5md", progress=False, units="furlongs")
    text = tmp_path / "text.h5md"
    text.write_text("not hdf5")
    with pytest.raises(FormatError, match="text.h5md"):
        open_h5md(text)
    plain = tmp_path / "plain.h5"
    with h5py.File(plain, "w") as f:
        f["data"] = np.zeros(3)
    with pytest.raises(FormatError, match="not an H5MD"):
        open_h5md(plain)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plain.h5", "text.h5md"]


def test_refuses_to_overwrite(tmp_path, growing):
    target = tmp_path / "t.h5md"
    to_h5md(growing, target, progress=False)
    with pytest.raises(FileExistsError):
        to_h5md(growing.isel(frame=[0]), target, progress=False)
    assert open_h5md(target).sizes["frame"] == 4
    to_h5md(growing.isel(frame=[0]), target, progress=False, overwrite=True)
    assert open_h5md(target).sizes["frame"] == 1


def test_accessor_and_open_trajectory(tmp_path, growing):
    out = growing.gran.to_h5md(tmp_path / "acc.h5md", progress=False)
    xr.testing.assert_identical(open_h5md(out), growing)
    trajectory = pytest.importorskip("granxr.io.trajectory")
    xr.testing.assert_identical(trajectory.open_trajectory(out), growing)


def test_row_aligned_round_trip(tmp_path, growing):
    # align="row": particle is a row number, ids are a variable with the int fill where absent
    rev = growing.isel(particle=slice(None, None, -1))
    present = np.isfinite(rev.x.values)
    ids = np.where(present, rev.particle.values, -2147483647)
    row = rev.drop_vars("particle").assign(id=(("frame", "particle"), ids))
    row["id"].encoding["_FillValue"] = -2147483647
    row = row.assign_coords(particle=np.arange(rev.sizes["particle"]))
    out = to_h5md(row, tmp_path / "row.h5md", progress=False)
    back = open_h5md(out)
    xr.testing.assert_identical(back, row)
    assert back.id.encoding["_FillValue"] == -2147483647
    with h5py.File(out) as f:  # H5MD readers see the absent particles through the id fill value
        assert f["particles/all/id/value"].fillvalue == -2147483647
