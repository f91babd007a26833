"""Units, writers (dump, CF NetCDF, streaming convert), the CLI and format dispatch."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

import granxr
from granxr.cli import main
from granxr.errors import UnitsWarning
from granxr.io.export.netcdf import convert, to_netcdf
from granxr.testing import INT_FILL, make_trajectory, write_dump
from granxr.units import SYSTEMS, conversion, to_units

# ---------------------------------------------------------------------------
# units


@pytest.mark.parametrize("system", sorted(SYSTEMS))
def test_units_round_trip_and_derived_quantities(system):
    ds = make_trajectory(10, 2, seed=0)
    out = to_units(ds, system)
    assert out.attrs["units_system"] == system and ds.attrs["units_system"] == "si"  # pure
    base = system.removesuffix("_pygran").removesuffix("_liggghts")
    length = {"si": 1, "micro": 1e6, "cgs": 1e2, "nano": 1e9}[base]
    mass = {"si": 1, "micro": 1e9, "cgs": 1e3, "nano": 1e12}[base]
    mass = {"micro_liggghts": 1e15, "nano_liggghts": 1e21}.get(system, mass)  # LIGGGHTS: pg, ag
    time = {"si": 1, "micro": 1e6, "cgs": 1, "nano": 1e9}
    time = 1 if system.endswith("_pygran") else time[base]  # PyGran's systems keep seconds
    np.testing.assert_allclose(out.x.values, ds.x.values * length, rtol=1e-14)
    np.testing.assert_allclose(out.vx.values, ds.vx.values * length / time, rtol=1e-14)
    np.testing.assert_allclose(out.fx.values, ds.fx.values * mass * length / time**2, rtol=1e-14)
    np.testing.assert_allclose(out.omegax.values, ds.omegax.values / time, rtol=1e-14)
    np.testing.assert_allclose(out.mass.values, ds.mass.values * mass, rtol=1e-14)
    np.testing.assert_allclose(out.time.values, ds.time.values * time, rtol=1e-14)
    np.testing.assert_allclose(out.box_hi.values, ds.box_hi.values * length, rtol=1e-14)
    assert out.type.dtype == np.int32 and out.type.encoding["_FillValue"] == INT_FILL
    back = to_units(out, "si")
    for name in ("x", "vx", "fx", "omegax", "mass", "radius"):
        np.testing.assert_allclose(back[name].values, ds[name].values, rtol=1e-14)
    assert back.fx.attrs["units"] == "N"


def test_unit_strings():
    assert to_units(make_trajectory(2, 1), "micro").x.attrs["units"] == "um"
    assert conversion("kg m-3", "cgs") == (0.001, "g cm-3")
    assert conversion("Pa", "micro")[1] == "ug um-1 us-2"
    assert conversion("N m", "si") == (1.0, "N m")
    assert conversion("weird units!", "micro") == (1.0, "weird units!")
    with pytest.raises(ValueError, match="unknown unit system"):
        conversion("m", "imperial")


def test_units_on_dataarray_and_on_open(tmp_path):
    ds = make_trajectory(5, 2, seed=1, dt=1e-5)
    da = to_units(ds.vx, "cgs")
    assert da.attrs["units"] == "cm s-1" and da.attrs["units_system"] == "cgs"
    assert ds.gran.to_units("nano").x.attrs["units"] == "nm"
    path = write_dump(ds, tmp_path / "u.dump")
    micro = granxr.open_trajectory(path, units="micro", dt=1e-5)
    np.testing.assert_allclose(micro.x.values, ds.x.values * 1e6, rtol=1e-14)
    assert micro.vx.attrs["units"] == "um us-1" and micro.attrs["units_system"] == "micro"
    np.testing.assert_allclose(micro.time.values, ds.time.values * 1e6)
    lazy = granxr.open_trajectory(path, units="micro", chunks={"frame": 1})
    assert isinstance(to_units(lazy, "si").x.data, type(lazy.x.data))  # dask stays dask


# ---------------------------------------------------------------------------
# writers


def _strip(ds):
    out = ds.copy()
    out.attrs = {}
    return out


@pytest.mark.parametrize(
    "kwargs",
    [dict(), dict(insert_over_time=True, boundary="pp pp fm"), dict(tilt=(2e-3, 1e-3, -5e-4))],
)
def test_to_dump_round_trip_exact(tmp_path, kwargs):
    ds = make_trajectory(25, 4, seed=5, **kwargs)
    path = tmp_path / "rt.dump"
    ds.gran.to_dump(path)
    back = granxr.open_trajectory(path, dt=1e-5).load()
    # exact, triclinic boxes too (their bounding-box values are chosen for it)
    xr.testing.assert_identical(_strip(back), _strip(ds))
    with pytest.raises(FileExistsError):
        ds.gran.to_dump(path)
    ds.gran.to_dump(path, overwrite=True)


def test_to_dump_of_corpus_is_exact(tmp_path, data_dir):
    real = granxr.open_trajectory(data_dir / "traj/contactModels/dump.newModels").load()
    path = tmp_path / "again.dump"
    real.gran.to_dump(path, fmt="%g")  # LIGGGHTS' own precision is enough for %g input
    back = granxr.open_trajectory(path).load()
    xr.testing.assert_identical(
        _strip(back.drop_vars("time", errors="ignore")),
        _strip(real.drop_vars("time", errors="ignore")),
    )


@pytest.mark.parametrize("compression", [None, "zlib"])
def test_netcdf_round_trip_identical(tmp_path, compression):
    ds = make_trajectory(20, 3, seed=2, insert_over_time=True, tilt=(1e-3, 0, 0))
    path = tmp_path / "t.nc"
    ds.gran.to_netcdf(path, compression=compression)
    with xr.open_dataset(path) as back:
        back = back.load()
    xr.testing.assert_identical(back, ds)
    assert back.type.dtype == np.int32 and (back.type.values == INT_FILL).any()
    assert back.x.encoding["chunksizes"] == (1, 20)
    assert back.x.encoding["zlib"] is (compression == "zlib")


def test_netcdf_of_lazy_corpus_and_streaming_convert_identical(tmp_path, data_dir):
    src = data_dir / "traj/chute_wear/dump.chute"
    lazy = granxr.open_trajectory(src, chunks={"frame": 2})
    to_netcdf(lazy, tmp_path / "a.nc")
    convert(src, tmp_path / "b.nc", progress=False)
    eager = granxr.open_trajectory(src).load()
    with xr.open_dataset(tmp_path / "a.nc") as a, xr.open_dataset(tmp_path / "b.nc") as b:
        xr.testing.assert_identical(a.load(), eager)
        xr.testing.assert_identical(b.load(), eager)
    with pytest.warns(UnitsWarning, match=r"c_ke \(no units\)"):  # c_ke: no units, kept
        reopened = granxr.open_trajectory(tmp_path / "b.nc", units="cgs")  # NetCDF by content
    assert reopened.attrs["units_system"] == "cgs"
    np.testing.assert_allclose(reopened.x.values, eager.x.values * 100)


def test_amber_convention_is_delegated(tmp_path, monkeypatch):
    calls = []
    import granxr.io.export.amber as amber

    monkeypatch.setattr(amber, "write_amber", lambda ds, path, **kw: calls.append((path, kw)))
    to_netcdf(make_trajectory(2, 1), tmp_path / "a.nc", convention="amber", layout="compact")
    assert calls == [(tmp_path / "a.nc", {"overwrite": False, "layout": "compact"})]
    with pytest.raises(TypeError, match="convention='cf'.*layout"):
        to_netcdf(make_trajectory(2, 1), tmp_path / "c.nc", layout="compact")
    with pytest.raises(ValueError, match="convention"):
        to_netcdf(make_trajectory(2, 1), tmp_path / "x.nc", convention="zarr")


# ---------------------------------------------------------------------------
# CLI


def test_cli_info(tmp_path, capsys, data_dir):
    assert (
        main(
            [
                "info",
                str(data_dir / "traj/chute_wear/dump.chute"),
                str(data_dir / "traj/insert_stream/sorted/dump.*.liggghts"),
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "frames: 7 (timesteps 5000 .. 100000)" in out
    assert "atoms per frame: min 64, max 853" in out
    assert "(3 files)" in out and "columns (9): id type x y z vx vy vz radius" in out
    assert "box (ff ff ff): -0.5 0.1  -0.2 0.2  -0.4 0.15" in out


def test_cli_convert_and_errors(tmp_path, capsys, data_dir):
    src = data_dir / "traj/packing/dump.packing"
    out = tmp_path / "p.nc"
    assert main(["convert", str(src), str(out), "--quiet"]) == 0
    with xr.open_dataset(out) as nc:
        xr.testing.assert_identical(nc.load(), granxr.open_trajectory(src).load())
    bad = tmp_path / "bad.dump"
    bad.write_text("not a dump\n")
    assert main(["info", str(bad)]) == 1
    assert "not a LIGGGHTS dump" in capsys.readouterr().err


# ---------------------------------------------------------------------------
# content dispatch to the other readers


def test_dispatch_by_content(tmp_path, monkeypatch):
    import granxr.io.export.h5md as h5md
    import granxr.io.vtk.particles as vtkp

    seen = []

    def fake(name):
        return lambda paths, **kw: seen.append((name, kw)) or xr.Dataset()

    monkeypatch.setattr(vtkp, "open_vtk_trajectory", fake("vtk"))
    monkeypatch.setattr(h5md, "open_h5md", fake("h5md"))
    legacy = tmp_path / "p_100.dat"  # extension says nothing: content decides
    legacy.write_text("# vtk DataFile Version 5.1\nGenerated by LIGGGHTS\nASCII\n")
    granxr.open_trajectory(legacy, columns=["radius"], dt=1e-5)
    xml = tmp_path / "p.vtk"
    xml.write_text('<?xml version="1.0"?>\n<VTKFile type="UnstructuredGrid">\n')
    granxr.open_trajectory(xml)
    import h5py

    with h5py.File(tmp_path / "t.h5", "w") as fh:
        fh.create_group("h5md")
    granxr.open_trajectory(tmp_path / "t.h5", units="micro")
    assert [s[0] for s in seen] == ["vtk", "vtk", "h5md"]
    assert seen[0][1] == {
        "units": "si",
        "columns": ["radius"],
        "dt": 1e-5,
        "chunks": None,
        "align": "id",
        "source_units": None,
    }
    assert seen[2][1] == {
        "units": "micro",
        "align": "id",
        "columns": None,
        "chunks": None,
        "dt": None,
    }


# PyGran leaves the dump open when it is garbage collected
@pytest.mark.filterwarnings("ignore::ResourceWarning")
@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_to_dump_read_by_ovito_and_pygran(tmp_path):
    """Peers are optional (benchmark environment); the test skips without them."""
    ds = make_trajectory(20, 3, seed=1, insert_over_time=True)
    path = tmp_path / "peers.dump"
    ds.gran.to_dump(path)
    ovito_io = pytest.importorskip("ovito.io")
    pipeline = ovito_io.import_file(str(path), multiple_frames=True)
    assert pipeline.source.num_frames == 3
    for k in range(3):
        data = pipeline.compute(k)
        ids = np.asarray(data.particles.identifiers)
        ref = ds.isel(frame=k).sel(particle=ids)
        np.testing.assert_allclose(
            np.asarray(data.particles.positions)[:, 2], ref.z.values, rtol=1e-15
        )  # OVITO's own float parser: within an ulp
    analysis = pytest.importorskip("pygran.analysis")
    system = analysis.System(Particles=str(path))
    counts = [system.Particles.natoms] + [system.Particles.natoms for _ in system]
    assert counts == ds.natoms.values.tolist()


def test_cli_convert_to_h5md_vtk_and_info_on_them(tmp_path, capsys, data_dir):
    pytest.importorskip("h5py")
    src = data_dir / "traj/packing/dump.packing"
    h5 = tmp_path / "p.h5md"
    assert main(["convert", str(src), str(h5), "--vtk", str(tmp_path / "vtk"), "-q"]) == 0
    assert h5.exists() and (tmp_path / "vtk").is_dir()
    capsys.readouterr()
    pvd = next((tmp_path / "vtk").glob("*.pvd"))
    assert main(["info", str(h5), str(pvd)]) == 0
    out = capsys.readouterr().out
    assert out.count("frames: 10 (timesteps 7000 .. 70000)") == 2
    assert "atoms per frame: min 338, max 338" in out
