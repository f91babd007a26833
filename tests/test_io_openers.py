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


def _eager_concat(parts):
    # the join before it was lazy (xr.concat of each file's Dataset, which read every value):
    # the reference the lazy join must equal
    fill = {
        n: v.encoding.get("_FillValue", granxr.testing.INT_FILL)
        for n, v in parts[0].data_vars.items()
        if v.dtype.kind in "iu"
    }
    sources = ", ".join(p.attrs["source"] for p in parts)
    out = xr.concat(
        [p.drop_vars("frame") for p in parts], dim="frame", join="outer", data_vars="minimal",
        coords="minimal", compat="override", combine_attrs="override", fill_value=fill,
    )  # fmt: skip
    for name, value in fill.items():
        out[name].encoding["_FillValue"] = value
    out = out.assign_coords(frame=("frame", np.arange(out.sizes["frame"])))
    out.attrs["source"] = sources
    return out


def _three_files(tmp_path, suffix, align, seed):
    """Five frames of a run with inserted particles in three files (2, 2, 1 frames); each
    file holds only the particles it has (the union grows), plus a per-frame observable."""
    ds0 = make_trajectory(n_particles=6, n_frames=5, seed=seed, insert_over_time=True)
    ds = granxr.open_trajectory(write_dump(ds0, tmp_path / "t.dump"), align=align).load()
    ds["energy"] = ("frame", np.arange(5.0) * seed, {"units": "J"})
    files = []
    for k, frames in enumerate([[0, 1], [2, 3], [4]]):
        part = ds.isel(frame=frames)
        if align == "id":
            part = part.isel(particle=np.flatnonzero(np.isfinite(part.x).any("frame").values))
        else:
            part = part.isel(particle=slice(0, int(part.natoms.max())))
        path = tmp_path / f"run{k}{suffix}"
        if suffix == ".nc":
            part.gran.to_netcdf(path, progress=False)
        else:
            part.gran.to_h5md(path, progress=False)
        files.append(str(path))
    return files


@pytest.mark.parametrize("seed", [3, 11])
@pytest.mark.parametrize("align", ["id", "row"])
@pytest.mark.parametrize("suffix", [".nc", ".h5md"])
def test_several_saved_files_are_joined_lazily_and_equal_the_eager_concat(
    tmp_path, monkeypatch, suffix, align, seed
):
    # was: xr.concat of the files' Datasets, which read every value of every file on open
    from granxr.io.export import h5md_read, netcdf_read
    from granxr.io.export.h5md import open_h5md
    from granxr.io.export.netcdf_read import open_netcdf

    files = _three_files(tmp_path, suffix, align, seed)
    reader = open_netcdf if suffix == ".nc" else open_h5md
    for options in ({}, {"units": "micro", "columns": ["x", "type"]}, {"dt": 1e-5}):
        ref = _eager_concat([reader(f, align=align, **options).load() for f in files])
        got = granxr.open_trajectory(files, align=align, **options)
        assert list(got.variables) == list(ref.variables), options
        for name, var in ref.variables.items():
            other = got.variables[name]
            assert (other.dims, other.dtype, other.attrs) == (var.dims, var.dtype, var.attrs)
            assert repr(other.encoding) == repr(var.encoding), (options, name)  # NaN fills
        assert got.attrs == ref.attrs
        xr.testing.assert_identical(got.load(), ref)

    x = _eager_concat([reader(f, align=align).load() for f in files]).x.values
    reads = []  # (file, frame key within it) of every per-particle read
    if suffix == ".nc":
        array, real = netcdf_read._StoredArray, netcdf_read._StoredArray._raw

        def counting(self, key):
            reads.append((self.variable.encoding["source"], key[0]))
            return real(self, key)
    else:
        array, real = h5md_read._H5Array, h5md_read._H5Array._raw

        def counting(self, key):
            reads.append((self.path, key[0]))
            return real(self, key)

    monkeypatch.setattr(array, "_raw", counting)
    lazy = granxr.open_trajectory(files, align=align)
    assert reads == []  # opening reads no per-particle value
    where = {0: (0, 0), 1: (0, 1), 2: (1, 0), 3: (1, 1), 4: (2, 0)}  # frame: file, its frame
    for k, (i, local) in where.items():
        reads.clear()
        values = lazy.isel(frame=k).x.values
        assert [r[0] for r in reads] == [files[i]], k  # one read, of file i only
        assert np.arange(3)[reads[0][1]].tolist() in (local, [local]), k  # of frame k only
        np.testing.assert_array_equal(values, x[k], strict=True)
    reads.clear()
    chunked = granxr.open_trajectory(files, align=align, chunks={"frame": 2})
    assert chunked.x.chunks[0] == (2, 2, 1) and reads == []  # chunks span the files
    np.testing.assert_array_equal(chunked.x[::-2].values, x[::-2], strict=True)
    assert sorted({r[0] for r in reads}) == sorted(files)


def test_saved_files_of_another_layout_are_refused_naming_the_file(tmp_path):
    ds = make_trajectory(n_particles=4, n_frames=2, seed=1)
    ds.gran.to_netcdf(tmp_path / "run1.nc")
    ds.drop_vars("vx").gran.to_netcdf(tmp_path / "run2.nc")
    with pytest.raises(FormatError, match=r"run2\.nc: variables .* differ"):
        granxr.open_trajectory([tmp_path / "run1.nc", tmp_path / "run2.nc"])
    ds.assign(q=ds.x.expand_dims(k=2, axis=2)).gran.to_netcdf(tmp_path / "run3.nc")
    ds.assign(q=ds.x).gran.to_netcdf(tmp_path / "run4.nc")
    with pytest.raises(FormatError, match=r"run4\.nc: q has dims \('frame', 'particle'\)"):
        granxr.open_trajectory([tmp_path / "run3.nc", tmp_path / "run4.nc"])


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


def test_is_log_agrees_with_sniff_on_every_bundled_file():
    """The log search's cheap test says "log" exactly where sniff does (all of tests/data)."""
    from granxr.io.sniff import is_log

    files = sorted(p for p in DATA.rglob("*") if p.is_file())
    assert len(files) > 50
    logs = [p for p in files if sniff(p).kind == "log"]
    assert logs, "tests/data holds LIGGGHTS logs"
    assert [p for p in files if is_log(p)] == logs
