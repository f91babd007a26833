"""The one NetCDF writer (granxr.io.export.netcdf.write_netcdf) behind to_netcdf, convert,
``granxr convert``, open_system(...).to_netcdf and ingest: one rule for an existing
target, integer dtypes kept, frames streamed in blocks."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from xarray.backends import BackendArray
from xarray.core import indexing

import granxr
from granxr.cli import main
from granxr.io import system
from granxr.io.export.netcdf import convert, to_netcdf, write_netcdf
from granxr.simulation.ingestion import ingest
from granxr.testing import make_trajectory, write_dump

DATA = Path(__file__).parent / "data"
STREAM = DATA / "traj/insert_stream"  # real LIGGGHTS output, particles inserted over time


def _source(tmp_path: Path, seed: int) -> Path:
    return Path(write_dump(make_trajectory(6, 3, seed=seed), tmp_path / f"src{seed}.dump"))


# name -> write(tmp_path, seed, target, overwrite); the default (overwrite=False) when None
WRITERS = {
    "to_netcdf": lambda d, s, t, o: to_netcdf(make_trajectory(6, 3, seed=s), t, **_ow(o)),
    "write_netcdf": lambda d, s, t, o: write_netcdf(
        make_trajectory(6, 3, seed=s), t, progress=False, **_ow(o)
    ),
    "convert": lambda d, s, t, o: convert(_source(d, s), t, progress=False, **_ow(o)),
    "system": lambda d, s, t, o: system.to_netcdf(
        granxr.open_system(particles=make_trajectory(6, 3, seed=s)), t, **_ow(o)
    ),
    "tree.gran": lambda d, s, t, o: granxr.open_system(
        particles=make_trajectory(6, 3, seed=s)
    ).gran.to_netcdf(t, **_ow(o)),
    "ingest": lambda d, s, t, o: ingest(
        {"particles": make_trajectory(6, 3, seed=s)}, t, progress=False, **_ow(o)
    ),
}


def _ow(overwrite):
    return {} if overwrite is None else {"overwrite": overwrite}


def _read(path: Path) -> xr.DataTree:
    with xr.open_datatree(path) as tree:
        return tree.load()


@pytest.mark.parametrize("kind", sorted(WRITERS))
def test_existing_target_is_refused_by_default_and_replaced_with_overwrite(tmp_path, kind):
    write = WRITERS[kind]
    target = tmp_path / "out.nc"
    write(tmp_path, 1, target, None)
    before = target.read_bytes()
    for overwrite in (None, False):
        with pytest.raises(FileExistsError, match=f"{target}.*overwrite=True"):
            write(tmp_path, 2, target, overwrite)
        assert target.read_bytes() == before
    write(tmp_path, 2, target, True)
    assert target.read_bytes() != before
    assert not [p for p in os.listdir(tmp_path) if ".granxr-tmp-" in p]  # replaced atomically
    name = "particles" if kind in ("system", "tree.gran", "ingest") else None
    back = _read(target)
    x = (back[name] if name else back).ds["x"].values
    np.testing.assert_array_equal(x, make_trajectory(6, 3, seed=2)["x"].values)


def test_a_dangling_symlink_counts_as_existing(tmp_path):
    target = tmp_path / "out.nc"
    target.symlink_to(tmp_path / "nowhere.nc")
    for kind, write in WRITERS.items():
        with pytest.raises(FileExistsError):
            write(tmp_path, 1, target, None)
        assert target.is_symlink() and not (tmp_path / "nowhere.nc").exists(), kind


@pytest.mark.parametrize("extra", [[], ["--vtk", "vtk"]], ids=["cf", "cf+vtk"])
def test_cli_convert_existing_target(tmp_path, capsys, extra):
    src = str(_source(tmp_path, 1))
    out = tmp_path / "out.nc"
    extra = [e if e != "vtk" else str(tmp_path / "vtk") for e in extra]
    assert main(["convert", src, str(out), "-q", *extra]) == 0
    before = out.read_bytes()
    capsys.readouterr()
    assert main(["convert", src, str(out), "-q", *extra]) == 1
    err = capsys.readouterr().err
    assert str(out) in err and "--overwrite" in err
    assert out.read_bytes() == before
    assert main(["convert", src, str(out), "-q", "--overwrite", "--compress", *extra]) == 0
    with xr.open_dataset(out) as back:
        assert back["x"].encoding["zlib"] is True  # --compress honoured with --vtk too


def test_cli_compress_with_amber_is_an_error(tmp_path, capsys):
    src = str(_source(tmp_path, 1))
    out = tmp_path / "a.nc"
    assert main(["convert", src, str(out), "-q", "--convention", "amber", "--compress"]) == 2
    assert "--compress" in capsys.readouterr().err and not out.exists()
    with pytest.raises(TypeError, match="compression"):
        to_netcdf(make_trajectory(3, 2), out, convention="amber", compression="zlib")


# ------------------------------------------------------------------- dtypes


def test_type_stays_int32_through_ingest_of_real_output(tmp_path):
    # regression: ingest wrote the integer columns with a _FillValue attribute, so they
    # came back as float64 with NaN
    ref = granxr.open_trajectory(STREAM / "dump.stream").load()
    assert ref["type"].dtype == np.int32 and (ref["type"].values == -2147483647).any()
    out = ingest(
        {"particles": STREAM / "dump.stream", "log": STREAM / "log.liggghts"},
        tmp_path / "run.nc",
        progress=False,
    )
    with xr.open_datatree(out) as tree:
        parts = tree["particles"].ds.load()
        assert set(tree.children) == {"particles", "log", "alignment"}
    for name in ("type", "ix", "iy", "iz"):
        assert parts[name].dtype == np.int32, name
        np.testing.assert_array_equal(parts[name].values, ref[name].values)
    assert parts["x"].dtype == np.float64
    np.testing.assert_array_equal(parts["x"].values, ref["x"].values)


@pytest.mark.parametrize("kind", sorted(WRITERS))
def test_every_writer_keeps_integer_dtypes(tmp_path, kind):
    target = tmp_path / "out.nc"
    WRITERS[kind](tmp_path, 3, target, None)
    back = _read(target)
    ds = back["particles"].ds if "particles" in back.children else back.ds
    ref = make_trajectory(6, 3, seed=3)
    assert ds["type"].dtype == ref["type"].dtype == np.int32
    assert ds["timestep"].dtype == np.int64


def test_same_tree_from_ingest_and_open_system(tmp_path):
    parts = make_trajectory(8, 4, seed=5, insert_over_time=True)
    a = ingest({"particles": parts}, tmp_path / "a.nc", progress=False)
    b = system.to_netcdf(granxr.open_system(particles=parts), tmp_path / "b.nc")
    ta, tb = _read(a), _read(b)
    for group in ("particles", "alignment"):
        xr.testing.assert_identical(ta[group].ds, tb[group].ds)
    expected = granxr.open_system(particles=parts)["particles"].ds  # parts + "complete"
    xr.testing.assert_identical(ta["particles"].ds, expected)


# ---------------------------------------------------------------- streaming


class _Recording(BackendArray):
    """A lazy (frame, particle) array that records how many frames each read asks for."""

    def __init__(self, values: np.ndarray, reads: list):
        self.values, self.reads = values, reads
        self.shape, self.dtype = values.shape, values.dtype

    def __getitem__(self, key):
        return indexing.explicit_indexing_adapter(
            key, self.shape, indexing.IndexingSupport.BASIC, self._raw
        )

    def _raw(self, key):
        out = self.values[key]
        self.reads.append(out.shape[0] if out.ndim == 2 else 1)
        return out


def _lazy(ds: xr.Dataset, reads: list) -> xr.Dataset:
    out = ds.copy()
    for name in ("x", "vx", "type"):
        lazy = indexing.LazilyIndexedArray(_Recording(ds[name].values, reads))
        out[name] = xr.Variable(ds[name].dims, lazy, ds[name].attrs, ds[name].encoding)
    return out


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_lazy_data_is_written_in_blocks_of_frames(tmp_path, seed):
    ds = make_trajectory(n_particles=50, n_frames=40, seed=seed, insert_over_time=True)
    reads: list[int] = []
    lazy = _lazy(ds, reads)
    per_frame = 50 * (8 + 8 + 4)  # x, vx (float64), type (int32)
    write_netcdf(lazy, tmp_path / "t.nc", progress=False, block_bytes=3 * per_frame)
    assert reads and max(reads) <= 3  # never more than one block of frames at a time
    assert sum(reads) == 3 * 40  # every frame of each of the three variables read once
    with xr.open_dataset(tmp_path / "t.nc") as back:
        xr.testing.assert_identical(back.load(), ds)


def test_tree_groups_stream_too(tmp_path):
    ds = make_trajectory(n_particles=20, n_frames=12, seed=4)
    reads: list[int] = []
    tree = granxr.open_system(particles=_lazy(ds, reads))
    out = write_netcdf(tree, tmp_path / "s.nc", progress=False, block_bytes=2 * 20 * 20)
    assert max(reads) <= 2 and sum(reads) == 3 * 12
    with xr.open_datatree(out) as back:
        assert back.identical(granxr.open_system(particles=ds))


def test_progress_bar_counts_frames(tmp_path, capsys):
    ds = make_trajectory(n_particles=5, n_frames=7, seed=0)
    write_netcdf(ds, tmp_path / "p.nc", progress=True, desc="writing test")
    err = capsys.readouterr().err
    assert "writing test" in err and "7/7" in err


def test_bad_options_are_errors_before_writing(tmp_path):
    ds = make_trajectory(n_particles=5, n_frames=2, seed=0)
    with pytest.raises(ValueError, match="compression"):
        write_netcdf(ds, tmp_path / "a.nc", compression="lz4")
    tree = granxr.open_system(particles=ds)
    with pytest.raises(ValueError, match="/nope"):
        write_netcdf(tree, tmp_path / "a.nc", encoding={"/nope": {"x": {"dtype": "f4"}}})
    with pytest.raises(TypeError, match="list"):
        write_netcdf([ds], tmp_path / "a.nc")
    assert os.listdir(tmp_path) == []


def test_contacts_dataset_is_one_group_and_streams_along_contact(tmp_path):
    # regression: open_system took a contacts Dataset for a mapping of named sources
    parts = make_trajectory(n_particles=6, n_frames=2, seed=1)
    rows = 7
    contacts = xr.Dataset(
        {"i": ("contact", np.arange(rows)), "overlap": ("contact", np.linspace(0, 1, rows))},
        coords={"timestep": ("contact", [0] * 3 + [1000] * 4), "step": ("step", [0, 1000]),
                "frame": ("contact", [0] * 3 + [1] * 4)},
    ).assign(ncontacts=("step", [3, 4]))  # fmt: skip
    tree = granxr.open_system(particles=parts, contacts=contacts)
    assert "/contacts" in tree.groups and "/contacts/i" not in tree.groups
    out = write_netcdf(tree, tmp_path / "c.nc", progress=False, block_bytes=16)  # 1 row/block
    with xr.open_datatree(out) as back:
        assert back.identical(tree)
    out = ingest({"particles": parts, "contacts": contacts}, tmp_path / "i.nc", progress=False)
    with xr.open_datatree(out) as back:
        xr.testing.assert_identical(back["contacts"].ds, tree["contacts"].ds)


@pytest.mark.parametrize("seed", [0, 1])
def test_a_frame_particle_string_variable_round_trips(tmp_path, seed):
    # was: "chunksizes must be a sequence with the same length as dimensions"
    ds = make_trajectory(n_particles=5, n_frames=3, seed=seed, insert_over_time=True)
    rng = np.random.default_rng(seed)
    names = rng.choice(np.array(["Si", "Fé", "Al2O3"], dtype=object), ds.x.shape)
    ds["element"] = (("frame", "particle"), np.where(np.isfinite(ds.x.values), names, ""))
    ds["label"] = ("particle", np.array([f"p{k}" for k in ds.particle.values]))  # "<U" text
    out = write_netcdf(ds, tmp_path / "s.nc", progress=False, block_bytes=1)
    with xr.open_dataset(out) as back:
        xr.testing.assert_identical(back.load(), ds)
        width = max(len(v.encode()) for v in names.ravel().tolist())  # "Fé": 3 bytes
        assert back.element.encoding["chunksizes"] == (1, 5, width)  # one frame per chunk
    # a dump's text column, read lazily, through to_netcdf and back through the reader
    dump = write_dump(ds.drop_vars("label"), tmp_path / "t.dump")
    lazy = granxr.open_trajectory(dump)
    lazy.gran.to_netcdf(tmp_path / "t.nc", progress=False)
    again = granxr.open_trajectory(tmp_path / "t.nc")
    assert again.element.dtype == object
    xr.testing.assert_identical(again.load(), lazy.load())
