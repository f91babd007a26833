"""The one builder of particle Datasets (granxr.io.particles.particle_dataset): every reader
(dump, VTK, H5MD, CF NetCDF) goes through it, and every open_trajectory option gives the same
Dataset from a dump and from the NetCDF and H5MD files written from it."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

import granxr
import granxr.io.particles as particles
from granxr.errors import FormatError
from granxr.testing import make_trajectory, write_dump

SEEDS = [3, 11]


def _dump(tmp_path, seed):
    ds = make_trajectory(n_particles=6, n_frames=3, seed=seed, insert_over_time=True)
    return write_dump(ds, tmp_path / "t.dump")


def test_every_reader_calls_the_builder_once(tmp_path, monkeypatch):
    import granxr.io.vtk.write

    calls = []
    real = particles.particle_dataset

    def counting(variables, **kw):
        calls.append(kw["format"])
        return real(variables, **kw)

    monkeypatch.setattr(particles, "particle_dataset", counting)
    dump = _dump(tmp_path, 0)
    ref = granxr.open_trajectory(dump)
    ref.gran.to_netcdf(tmp_path / "t.nc")
    ref.gran.to_h5md(tmp_path / "t.h5md", progress=False)
    vtk = granxr.io.vtk.write.to_vtk(ref, tmp_path / "vtk", progress=False)
    calls.clear()
    for path in (dump, tmp_path / "t.nc", tmp_path / "t.h5md", vtk):
        granxr.open_trajectory(path)
    assert calls == ["liggghts-dump", "netcdf", "h5md", "vtk-xml"]


OPTIONS = [
    {},
    {"units": "micro"},
    {"units": "cgs", "columns": ["x", "type", "radius"]},
    {"units": "micro", "chunks": {"frame": 1}, "dt": 2e-5},
    {"refresh_index": True, "columns": ["vx", "ix"], "dt": 1e-5},
    {"units": "nano", "chunks": {"frame": 2}},
]


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("align", ["id", "row"])
def test_every_option_gives_the_same_dataset_from_dump_netcdf_and_h5md(tmp_path, seed, align):
    dump = _dump(tmp_path, seed)
    written = granxr.open_trajectory(dump, align=align)  # SI, no time (no log, no dt)
    written.gran.to_netcdf(tmp_path / "t.nc")
    written.gran.to_h5md(tmp_path / "t.h5md", progress=False)
    for options in OPTIONS:
        a = granxr.open_trajectory(dump, align=align, **options)
        for saved in (tmp_path / "t.nc", tmp_path / "t.h5md"):
            b = granxr.open_trajectory(saved, align=align, **options)
            where = f"{saved.name} {options}"
            assert list(b.data_vars) == list(a.data_vars), where
            assert dict(b.sizes) == dict(a.sizes), where
            assert a.attrs == b.attrs, where
            for name, var in a.variables.items():
                other = b.variables[name]
                assert other.dims == var.dims and other.dtype == var.dtype, (where, name)
                assert other.attrs == var.attrs, (where, name)
                assert other.chunks == var.chunks, (where, name)
                fill = var.encoding.get("_FillValue")
                assert other.encoding.get("_FillValue") == fill, (where, name)
            xr.testing.assert_identical(a.compute(), b.compute())
        if "units" in options:  # and the values are the dump's, converted
            si = granxr.open_trajectory(dump, align=align, columns=options.get("columns"))
            factor = {"micro": 1e6, "cgs": 1e2, "nano": 1e9}[options["units"]]
            np.testing.assert_allclose(a.x.values, si.x.values * factor, rtol=1e-14)
    other = {"id": "row", "row": "id"}[align]
    for saved in (tmp_path / "t.nc", tmp_path / "t.h5md"):
        with pytest.raises(ValueError, match=f"align={align!r}"):
            granxr.open_trajectory(saved, align=other)


def test_saved_files_are_read_lazily(tmp_path, monkeypatch):
    from granxr.io.export import h5md_read, netcdf_read

    ds = make_trajectory(n_particles=4, n_frames=2, seed=1)
    ds.gran.to_netcdf(tmp_path / "t.nc")
    ds.gran.to_h5md(tmp_path / "t.h5md", progress=False)

    def touched(self, key):
        raise RuntimeError("read")

    monkeypatch.setattr(netcdf_read._StoredArray, "_raw", touched)
    monkeypatch.setattr(h5md_read._H5Array, "_raw", touched)
    for path in (tmp_path / "t.nc", tmp_path / "t.h5md"):
        lazy = granxr.open_trajectory(path, units="micro")  # opening reads no particle values
        assert lazy.x.attrs["units"] == "um"
        with pytest.raises(RuntimeError, match="read"):
            _ = lazy.x.values


def test_a_netcdf_file_that_is_not_a_trajectory_is_refused(tmp_path):
    from granxr.io.export.netcdf_read import open_netcdf

    path = tmp_path / "grid.nc"
    xr.Dataset(
        {"t": (("lat", "lon"), np.zeros((2, 3)))}, attrs={"Conventions": "CF-1.8"}
    ).to_netcdf(path)
    with pytest.raises(FormatError, match="grid.nc.*not a particles file"):
        open_netcdf(path)
    ds = make_trajectory(n_particles=3, n_frames=2, seed=0)
    ds.gran.to_netcdf(tmp_path / "t.nc")
    with pytest.raises(KeyError, match="nope"):
        open_netcdf(tmp_path / "t.nc", columns=["x", "nope"])


def test_a_stored_variable_the_builder_does_not_make_is_kept(tmp_path):
    # a per-frame observable and a per-particle constant come back as they were written
    ds = make_trajectory(n_particles=4, n_frames=3, seed=2)
    ds["energy"] = ("frame", np.array([1.0, 2.0, 3.0]), {"units": "J"})
    ds = ds.assign_coords(density=("particle", np.full(4, 2500.0), {"units": "kg m-3"}))
    ds.gran.to_netcdf(tmp_path / "t.nc")
    xr.testing.assert_identical(granxr.open_trajectory(tmp_path / "t.nc").load(), ds)
    micro = granxr.open_trajectory(tmp_path / "t.nc", units="micro")
    assert micro.energy.attrs["units"] == "ug um2 us-2" and micro.density.attrs["units"]
