"""Openers: one sniffer, one path expander; each former silent wrong answer has a test here."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

import granxr
from granxr.errors import DumpFormatError, FormatError
from granxr.io.paths import expand, sort_key
from granxr.io.sniff import sniff
from granxr.testing import make_trajectory, write_dump, write_dump_per_proc

DATA = Path(__file__).parent / "data"
VTK = DATA / "vtk"


@pytest.mark.parametrize(
    ("path", "kind"),
    [
        ("vtk/chute_wear/post/chute_5000.vtk", "vtk-particles"),
        ("vtk/chute_wear/post/chute_boundingBox_5000.vtk", "vtk-box"),
        ("vtk/chute_wear/post/meshall_100000.vtk", "vtk-mesh"),
        ("vtk/chute_wear/post/dump.chute.first_frame", "dump"),
        ("vtk/insert_stream/post/decomp_100000.vtk", "vtk-decomposition"),
        ("vtk/insert_stream/post/face_100000.stl", "stl"),
        ("vtk/packing/post/atomvtk_70000.vtk", "vtk-particles"),
        ("vtk/packing/log.liggghts", "log"),
    ],
)
def test_sniff_real_liggghts_files(path, kind):
    assert sniff(DATA / path).kind == kind


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_plain_glob_over_per_processor_dumps_is_merged(tmp_path, seed):
    # was: every timestep twice, in name order, no warning
    ds = make_trajectory(n_particles=7, n_frames=3, seed=seed)
    write_dump_per_proc(ds, tmp_path / "dump.%.*.txt", n_procs=2)
    by_glob = granxr.open_trajectory(str(tmp_path / "dump.*.txt"))
    by_pattern = granxr.open_trajectory(str(tmp_path / "dump.%.*.txt"))
    assert by_glob.timestep.values.tolist() == ds.timestep.values.tolist()
    xr.testing.assert_identical(by_glob.load(), by_pattern.load())
    assert expand(str(tmp_path / "dump.*.txt")).per_processor


def test_files_holding_the_same_timesteps_are_refused(tmp_path):
    # pieces whose names say nothing (no rank field): refuse, pointing at the % pattern
    ds = make_trajectory(n_particles=6, n_frames=2, seed=3)
    a = write_dump(ds.isel(particle=slice(0, 3)), tmp_path / "left.dump")
    b = write_dump(ds.isel(particle=slice(3, 6)), tmp_path / "right.dump")
    with pytest.raises(DumpFormatError, match="'%'") as err:
        granxr.open_trajectory([a, b])
    assert "right.dump" in str(err.value) and "left.dump" in str(err.value)


def test_restarts_sharing_one_boundary_step_still_read(tmp_path):
    ds = make_trajectory(n_particles=4, n_frames=3, seed=4)
    a = write_dump(ds.isel(frame=[0, 1]), tmp_path / "run1.dump")
    b = write_dump(ds.isel(frame=[1, 2]), tmp_path / "run2.dump")
    out = granxr.open_trajectory([a, b])
    assert out.timestep.values.tolist() == [0, 1000, 1000, 2000]


def test_one_sort_rule():
    names = ["d_100.vtk", "d_20.vtk", "d.vtk", "d_3.vtk"]
    assert sorted(names, key=sort_key) == ["d_3.vtk", "d_20.vtk", "d_100.vtk", "d.vtk"]


def test_open_mesh_on_a_text_dump_names_the_right_opener():
    # was: "binary STL declares 540356654 facets"
    path = VTK / "chute_wear/post/dump.chute.first_frame"
    with pytest.raises(FormatError, match="open_trajectory") as err:
        granxr.open_mesh(path)
    assert str(path) in str(err.value) and "text dump" in str(err.value)


def test_open_trajectory_on_a_mesh_vtk_names_open_mesh():
    # was: "no 'id' array"
    path = VTK / "chute_wear/post/meshall_100000.vtk"
    with pytest.raises(FormatError, match="open_mesh") as err:
        granxr.open_trajectory(path)
    assert str(path) in str(err.value) and "mesh" in str(err.value)


def test_open_trajectory_on_a_bounding_box_says_what_it_is():
    # was: "no particle VTK files in '<file>'"
    path = VTK / "chute_wear/post/chute_boundingBox_5000.vtk"
    with pytest.raises(FormatError, match="boundingBox") as err:
        granxr.open_trajectory(path)
    assert str(path) in str(err.value)


@pytest.mark.parametrize("opener", [granxr.open_mesh, granxr.open_trajectory])
def test_decomposition_vtk_is_refused(opener):
    # open_mesh was: a 0-cell mesh
    path = VTK / "insert_stream/post/decomp_100000.vtk"
    with pytest.raises(FormatError, match="decomposition") as err:
        opener(path)
    assert str(path) in str(err.value)


def test_open_contacts_on_a_particle_dump_is_refused(tmp_path):
    # was: one "contact" per particle row
    ds = make_trajectory(n_particles=5, n_frames=2, seed=0)
    path = write_dump(ds, tmp_path / "dump.particles")
    with pytest.raises(FormatError, match="open_trajectory") as err:
        granxr.open_contacts(path)
    assert "dump.particles" in str(err.value)


def test_vtk_align_row_gives_an_id_variable():
    # was: no id variable
    path = VTK / "chute_wear/post/chute_5000.vtk"
    by_id = granxr.open_trajectory(path)
    rows = granxr.open_trajectory(path, align="row")
    assert "id" in rows.data_vars and rows.particle.attrs["long_name"] == "row in frame"
    ids = rows.id.values[0]
    assert sorted(ids[ids != granxr.testing.INT_FILL].tolist()) == by_id.particle.values.tolist()
    k = int(np.flatnonzero(ids == by_id.particle.values[0])[0])
    assert float(rows.x[0, k]) == float(by_id.x[0, 0])


def test_vtk_dt_gives_time_in_the_requested_units():
    path = VTK / "chute_wear/post/chute_5000.vtk"
    ds = granxr.open_trajectory(path, dt=2e-5, units="micro", refresh_index=True)
    assert ds.time.values.tolist() == pytest.approx([5000 * 2e-5 * 1e6])  # micro: us
    assert ds.time.attrs["units"] == "us"


def _two_runs(tmp_path, suffix, write):
    ds = make_trajectory(n_particles=5, n_frames=4, seed=5, insert_over_time=True)
    first = write(ds.isel(frame=[0, 1]), tmp_path / f"run1{suffix}")
    second = write(ds.isel(frame=[2, 3]), tmp_path / f"run2{suffix}")
    return ds, first, second


def test_several_netcdf_files_are_concatenated_along_frame(tmp_path):
    # was: the first file's frames only
    def write(part, path):
        part = part.isel(particle=np.flatnonzero(np.isfinite(part.x).any("frame").values))
        part.gran.to_netcdf(path)
        return path

    ds, *_ = _two_runs(tmp_path, ".nc", write)
    out = granxr.open_trajectory(str(tmp_path / "run*.nc"))
    assert out.timestep.values.tolist() == ds.timestep.values.tolist()
    assert out.frame.values.tolist() == [0, 1, 2, 3]
    np.testing.assert_array_equal(out.x.values, ds.x.values)


def test_several_h5md_files_are_concatenated_along_frame(tmp_path):
    def write(part, path):
        part.gran.to_h5md(path, progress=False)
        return path

    ds, *_ = _two_runs(tmp_path, ".h5md", write)
    out = granxr.open_trajectory(str(tmp_path / "run*.h5md"), dt=1e-5)
    assert out.timestep.values.tolist() == ds.timestep.values.tolist()
    np.testing.assert_array_equal(out.x.values, ds.x.values)
    assert out.time.values.tolist() == pytest.approx((ds.timestep.values * 1e-5).tolist())


def test_saved_files_refuse_an_alignment_they_do_not_hold(tmp_path):
    ds = make_trajectory(n_particles=3, n_frames=2, seed=0)
    path = tmp_path / "t.nc"
    ds.gran.to_netcdf(path)
    with pytest.raises(ValueError, match="align='id'"):
        granxr.open_trajectory(path, align="row")
    with pytest.raises(KeyError, match="nope"):
        granxr.open_trajectory(path, columns=["x", "nope"])


def test_folder_is_expanded_to_its_particle_files(tmp_path):
    src = VTK / "packing/post"
    for name in ("packing_7000.vtk", "packing_boundingBox_7000.vtk", "packing_70000.vtk"):
        shutil.copy(src / name, tmp_path / name)
    (tmp_path / "notes.txt").write_text("not a particle file\n")
    ds = granxr.open_trajectory(tmp_path)
    assert ds.timestep.values.tolist() == [7000, 70000]


# every open_trajectory option is honoured by every reader, or refused with a clear error
def _write_reader_file(kind, tmp_path):
    ds = make_trajectory(n_particles=5, n_frames=3, seed=7, insert_over_time=True)
    if kind == "dump":
        return ds, write_dump(ds, tmp_path / "t.dump")
    if kind == "vtk":
        return ds, granxr.io.vtk.write.to_vtk(ds, tmp_path / "vtk", progress=False)
    if kind == "h5md":
        return ds, ds.gran.to_h5md(tmp_path / "t.h5md", progress=False)
    path = tmp_path / "t.nc"
    ds.gran.to_netcdf(path)
    return ds, path


READERS = ["dump", "vtk", "h5md", "netcdf"]


@pytest.mark.parametrize("kind", READERS)
def test_every_reader_honours_units_columns_chunks_dt(tmp_path, kind):
    import granxr.io.vtk.write  # noqa: F401  (to_vtk)

    ds, path = _write_reader_file(kind, tmp_path)
    si = granxr.open_trajectory(path)
    micro = granxr.open_trajectory(path, units="micro")
    assert micro.x.attrs["units"] == "um" and micro.attrs["units_system"] == "micro"
    np.testing.assert_allclose(micro.x.values, si.x.values * 1e6, rtol=1e-12)
    np.testing.assert_allclose(micro.box_hi.values, si.box_hi.values * 1e6, rtol=1e-12)
    np.testing.assert_allclose(si.x.values, ds.x.values, rtol=1e-12)
    only = granxr.open_trajectory(path, columns=["x", "radius"])
    assert sorted(n for n, v in only.data_vars.items() if "particle" in v.dims) == ["radius", "x"]
    with pytest.raises(KeyError, match="nope"):
        granxr.open_trajectory(path, columns=["x", "nope"])
    lazy = granxr.open_trajectory(path, chunks={"frame": 1})
    assert lazy.x.chunks[0] == (1, 1, 1)
    np.testing.assert_array_equal(lazy.x.values, si.x.values)
    timed = granxr.open_trajectory(path, dt=2e-5, units="micro")
    np.testing.assert_allclose(timed.time.values, ds.timestep.values * 2e-5 * 1e6)
    assert timed.time.attrs["units"] == "us"
    fresh = granxr.open_trajectory(path, refresh_index=True)
    xr.testing.assert_identical(fresh.load(), si.load())


@pytest.mark.parametrize("kind", READERS)
def test_every_reader_aligns_by_row_or_refuses(tmp_path, kind):
    ds, path = _write_reader_file(kind, tmp_path)
    if kind in ("h5md", "netcdf"):  # saved files are not re-aligned
        with pytest.raises(ValueError, match="align='id'") as err:
            granxr.open_trajectory(path, align="row")
        assert str(path) in str(err.value)
        return
    rows = granxr.open_trajectory(path, align="row")
    assert rows.particle.attrs["long_name"] == "row in frame"
    assert rows.id.encoding["_FillValue"] == granxr.testing.INT_FILL
    ids, x = rows.id.values, rows.x.values
    for k in range(ds.sizes["frame"]):
        present = ids[k] != granxr.testing.INT_FILL
        expected = ds.particle.values[np.isfinite(ds.x.values[k])].tolist()
        assert sorted(ids[k][present].tolist()) == expected
        assert int(rows.natoms[k]) == int(present.sum())
        np.testing.assert_allclose(x[k][present], ds.x.sel(particle=ids[k][present]).values[k])


@pytest.mark.parametrize("kind", READERS)
@pytest.mark.parametrize(("option", "value"), [("units", "furlong"), ("align", "rows")])
def test_every_reader_refuses_a_bad_option(tmp_path, kind, option, value):
    _, path = _write_reader_file(kind, tmp_path)
    with pytest.raises(ValueError, match=repr(value)):
        granxr.open_trajectory(path, **{option: value})


def test_dump_and_vtk_readers_build_the_same_dataset(tmp_path):
    # one builder: the same attrs, coordinates and encodings from a dump and its VTK export
    import granxr.io.vtk.write  # noqa: F401

    ds, dump = _write_reader_file("dump", tmp_path)
    vtk = granxr.io.vtk.write.to_vtk(ds, tmp_path / "vtk", progress=False)
    a = granxr.open_trajectory(dump, columns=["x", "type", "radius"], dt=1e-5, units="cgs")
    b = granxr.open_trajectory(vtk, columns=["x", "type", "radius"], dt=1e-5, units="cgs")
    for name in ("x", "type", "radius", "box_lo", "particle", "time", "timestep", "natoms"):
        assert a[name].attrs == b[name].attrs, name
        assert a[name].dtype == b[name].dtype, name
        assert a[name].encoding.get("_FillValue") == b[name].encoding.get("_FillValue"), name
    xr.testing.assert_allclose(a.drop_vars(["box_lo", "box_hi"]), b.drop_vars(["box_lo", "box_hi"]))
    assert set(a.attrs) == set(b.attrs)


@pytest.mark.parametrize("log_name", ["log.liggghts", "run.txt", "liggghts.out"])
def test_time_comes_from_the_runs_log_whatever_its_name(tmp_path, log_name):
    # a run logged with -log run.txt, or only its screen saved, still gives time
    src = DATA / "traj" / "chute_wear"
    shutil.copy(src / "dump.chute", tmp_path / "dump.chute")
    shutil.copy(src / "log.liggghts", tmp_path / log_name)
    (tmp_path / "notes.txt").write_text("not a log\n")
    ds = granxr.open_trajectory(tmp_path / "dump.chute")
    reference = granxr.open_trajectory(src / "dump.chute")
    np.testing.assert_array_equal(ds["time"].values, reference["time"].values)


def test_no_log_gives_no_time(tmp_path):
    shutil.copy(DATA / "traj" / "chute_wear" / "dump.chute", tmp_path / "dump.chute")
    (tmp_path / "notes.txt").write_text("not a log\n")
    assert "time" not in granxr.open_trajectory(tmp_path / "dump.chute").coords
