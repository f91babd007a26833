"""Real LIGGGHTS output through every export path: the ``granxr convert`` CLI,
OVITO and MDAnalysis on the AMBER file, exact H5MD round trip, VTK read back,
and the CF checker on the native CF NetCDF export."""

from __future__ import annotations

import contextlib
import io
import shutil
from pathlib import Path

import netCDF4
import numpy as np
import pytest
import xarray as xr

import granxr
from granxr.cli import main
from granxr.io.vtk.generic import read_vtk

DATA = Path(__file__).parent / "data" / "export"
COUNTS = [300, 300, 600, 900]


@pytest.fixture
def run(tmp_path):
    """The dump and its log copied to a scratch folder (the reader writes an index beside it)."""
    for name in ("stream.dump", "log.liggghts"):
        shutil.copy(DATA / name, tmp_path / name)
    return tmp_path


def test_cli_convert_amber(run):
    out = run / "out.nc"
    assert main(["convert", str(run / "stream.dump"), str(out), "--convention", "amber", "-q"]) == 0
    ds = granxr.open_trajectory(run / "stream.dump")
    with netCDF4.Dataset(out) as f:
        assert f.Conventions == "AMBER" and f.data_model == "NETCDF3_64BIT_OFFSET"
        assert f["natoms"][:].tolist() == COUNTS
        np.testing.assert_allclose(f["time"][:], ds.time.values * 1e12)
    ovito_io = pytest.importorskip("ovito.io")
    pipeline = ovito_io.import_file(str(out))
    assert pipeline.source.num_frames == 4
    for k, n in enumerate(COUNTS):
        data = pipeline.compute(k)
        assert data.particles.count == n
        ids = np.asarray(data.particles["Particle Identifier"])
        fr = ds.isel(frame=k).sel(particle=ids)
        pos = np.stack([fr.x, fr.y, fr.z], axis=1) * 1e10
        np.testing.assert_allclose(np.asarray(data.particles.positions), pos, rtol=1e-6)
        lo, hi = ds.box_lo[k].values * 1e10, ds.box_hi[k].values * 1e10
        np.testing.assert_allclose(np.asarray(data.cell[:, 3]), lo)  # the box changes per frame
        np.testing.assert_allclose(np.diag(np.asarray(data.cell[:, :3])), hi - lo)


def test_cli_convert_h5md_and_vtk(run):
    out, vtk = run / "out.h5md", run / "vtk"
    argv = ["convert", str(run / "stream.dump"), str(out), "--vtk", str(vtk), "-q"]
    assert main(argv) == 0
    ds = granxr.open_trajectory(run / "stream.dump").load()
    xr.testing.assert_identical(granxr.open_trajectory(out).load(), ds)
    pvd = vtk / "particles.pvd"
    collection = read_vtk(pvd)
    assert [b.data.n_points for b in collection.blocks] == COUNTS
    times = [float(b.attrs["timestep"]) for b in collection.blocks]
    assert times == ds.time.values.tolist()  # real simulation times for ParaView's slider


def test_mdanalysis_reads_real_amber(run):
    mda = pytest.importorskip("MDAnalysis")
    ds = granxr.open_trajectory(run / "stream.dump")
    out = ds.gran.to_netcdf(run / "t.nc", convention="amber", progress=False)
    u = mda.Universe.empty(max(COUNTS), trajectory=False)
    u.load_new(str(out), format="NCDF")
    assert len(u.trajectory) == 4 and u.atoms.n_atoms == 900
    ts = u.trajectory[2]
    fr = ds.isel(frame=2)
    keep = np.isfinite(fr.x.values)
    np.testing.assert_allclose(ts.positions[:600, 2], fr.z.values[keep] * 1e10, rtol=1e-6)


# ------------------------------------------------------------------ CF checks


def _cf_check(path: Path) -> dict:
    """Run the CF checker (cfchecker, CF-1.8 rules: its newest) with the offline tables."""
    cfchecks = pytest.importorskip("cfchecker.cfchecks")
    tables = DATA / "cf-tables"
    checker = cfchecks.CFChecker(
        cfStandardNamesXML=str(tables / "standard-names.xml"),
        cfAreaTypesXML=str(tables / "area-types.xml"),
        cfRegionNamesXML=str(tables / "regions.xml"),
        version=cfchecks.CFVersion((1, 8)),
        silent=True,
    )
    with contextlib.redirect_stdout(io.StringIO()):
        return checker.checker(str(path))


def _errors(result: dict) -> dict:
    found = {"global": result["global"]["FATAL"] + result["global"]["ERROR"]}
    for name, res in result["variables"].items():
        found[name] = res["FATAL"] + res["ERROR"]
    return {k: v for k, v in found.items() if v}


def _cf_file(run, ds, name="cf.nc") -> Path:
    path = run / name
    ds.gran.to_netcdf(path)
    # cfchecker 4.1 knows CF up to 1.8 and rejects the newer version string itself
    with netCDF4.Dataset(path, "a") as f:
        assert f.Conventions == "CF-1.11"
        f.Conventions = "CF-1.8"
    return path


def test_native_cf_export_passes_the_cf_checker(run):
    pytest.importorskip("granxr.io.export.netcdf")
    ds = granxr.open_trajectory(run / "stream.dump")
    # the string coordinate `spatial` is checked separately below
    result = _cf_check(_cf_file(run, ds.drop_vars("spatial")))
    assert _errors(result) == {}
    assert set(result["variables"]) >= {"x", "vx", "radius", "box_lo", "particle", "time"}


def test_native_cf_export_with_string_coordinate(run):
    pytest.importorskip("granxr.io.export.netcdf")
    ds = granxr.open_trajectory(run / "stream.dump")
    assert _errors(_cf_check(_cf_file(run, ds))) == {}


def test_cli_convert_twice_replaces_the_outputs(run):
    # like the NetCDF outputs of `granxr convert`, a second run replaces the files
    argv = ["convert", str(run / "stream.dump"), str(run / "o.h5md"), "--vtk", str(run / "v"), "-q"]
    argv.append("--overwrite")
    assert main(argv) == 0
    (run / "v" / "particles_25000.vtu").unlink()
    assert main(argv) == 0
    assert (run / "v" / "particles_25000.vtu").exists()
