"""Atomic writes: every granxr writer leaves the old complete file or nothing, never half a file.

Three parts, one unit (``granxr._atomic`` and the writers built on it):

- the helpers themselves: modes under any umask, refusal of an existing target, cleanup,
  old-file survival, threads;
- every exporter, failing or killed midway, leaves nothing under the target name, and an
  existing target survives;
- every writer SIGKILLed at a random moment of its write (in a forked child of
  ``tests/_writer_child.py``) leaves the old file byte for byte, or no file.
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
import zlib
from pathlib import Path

import dask
import dask.array as dsa
import numpy as np
import pytest
import xarray as xr

import granxr
from granxr import _atomic
from granxr._atomic import (
    atomic_folder,
    atomic_path,
    current_umask,
    default_dir_mode,
    default_file_mode,
)
from granxr.analysis.imaging import write_images
from granxr.errors import ExportError
from granxr.io import system
from granxr.io.dump.index import sidecar_path
from granxr.io.export.amber import write_amber
from granxr.io.export.h5md import to_h5md
from granxr.io.vtk.generic import read_vtk, write_vtk
from granxr.io.vtk.model import VTK_TRIANGLE, VTKData
from granxr.io.vtk.write import to_vtk
from granxr.simulation.ingestion import ingest
from granxr.simulation.scene import example_scene, write_atomic
from granxr.testing import make_trajectory

# ---------------------------------------------------------------- from the atomic writes tests


class Boom(RuntimeError):
    pass


@pytest.fixture(params=[0o022, 0o077], ids=["umask022", "umask077"])
def umask(request):
    old = os.umask(request.param)
    try:
        yield request.param
    finally:
        os.umask(old)


def _mode(path: Path) -> int:
    return path.stat().st_mode & 0o777


def _listing(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` (hidden ones too) with its bytes."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


def _failing(ds: xr.Dataset, bad_frame: int = 1) -> xr.Dataset:
    """``ds`` whose x raises when frame ``bad_frame`` is computed (a failure midway)."""
    ds = ds.chunk({"frame": 1})

    def maybe_fail(block, block_info=None):
        if block_info[0]["chunk-location"][0] == bad_frame:
            raise Boom(f"frame {bad_frame}")
        return block

    out = ds.copy()
    x = dsa.map_blocks(maybe_fail, ds.x.data, meta=np.empty((0, 0)))
    out["x"] = (("frame", "particle"), x, ds.x.attrs)
    return out


def _vtk_data(value: float) -> VTKData:
    return VTKData(
        kind="polydata",
        path="",
        points=np.eye(3, dtype=np.float32),
        connectivity=np.arange(3),
        offsets=np.array([0, 3]),
        cell_types=np.array([VTK_TRIANGLE], np.uint8),
        cell_data={"wear": np.array([value])},
    )


def _image(seed: int) -> xr.DataArray:
    rng = np.random.default_rng(seed)
    return xr.DataArray(rng.random((2, 4, 5)) > 0.5, dims=("z", "row", "col"))


# name -> (target name, write(data_seed, target, overwrite)); every one refuses an existing
# target unless overwrite is true
def _traj(seed: int) -> xr.Dataset:
    return make_trajectory(n_particles=6, n_frames=3, seed=seed)


WRITERS = {
    "amber": ("t.nc", lambda d, t, o: write_amber(d, t, overwrite=o, progress=False)),
    "h5md": ("t.h5md", lambda d, t, o: to_h5md(d, t, overwrite=o, progress=False)),
    "vtk_export": ("vtk", lambda d, t, o: to_vtk(d, t, overwrite=o, progress=False)),
    "ingest": ("run.nc", lambda d, t, o: ingest({"particles": d}, t, overwrite=o, progress=False)),
    "system": (
        "system.nc",
        lambda d, t, o: system.to_netcdf(granxr.open_system(particles=d), t, overwrite=o),
    ),
}
OTHER_WRITERS = {  # always replace; their data is not a trajectory
    "write_vtk": ("tri.vtp", lambda s, t: write_vtk(t, _vtk_data(s), format="xml", binary=True)),
    "write_atomic": ("in.deck", lambda s, t: write_atomic(t, f"variable a equal {s}\n")),
    "scene_save": ("scene.toml", lambda s, t: example_scene().save(t)),
    "write_images": ("images", lambda s, t: write_images(_image(s), t, format="png")),
}
ALL = sorted(WRITERS) + sorted(OTHER_WRITERS)


def _write(kind: str, folder: Path, seed: int, overwrite: bool = True) -> Path:
    if kind in WRITERS:
        name, write = WRITERS[kind]
        write(_traj(seed), folder / name, overwrite)
    else:
        name, write = OTHER_WRITERS[kind]
        write(seed, folder / name)
    return folder / name


# --------------------------------------------------------------------- modes


def test_umask_is_read_and_not_changed(umask, monkeypatch):
    assert current_umask() == umask
    assert default_file_mode() == 0o666 & ~umask
    assert default_dir_mode() == 0o777 & ~umask
    if os.path.exists(_atomic._PROC_STATUS):
        # on Linux the umask comes from /proc: setting it (even briefly) is never needed
        def forbidden(mask):
            raise AssertionError("os.umask called")

        monkeypatch.setattr(os, "umask", forbidden)
        assert default_file_mode() == 0o666 & ~umask


def test_umask_fallback_restores_it(umask, monkeypatch, tmp_path):
    monkeypatch.setattr(_atomic, "_PROC_STATUS", str(tmp_path / "missing"))
    masks = []

    def read():
        for _ in range(200):
            masks.append(current_umask())

    threads = [threading.Thread(target=read) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert set(masks) == {umask}  # the lock keeps concurrent set-and-restore calls apart
    assert os.umask(umask) == umask  # and the process umask is back


@pytest.mark.parametrize("kind", ALL)
def test_writers_give_the_usual_modes(tmp_path, umask, kind):
    out = _write(kind, tmp_path, seed=1)
    paths = [out, *out.rglob("*")] if out.is_dir() else [out]
    for p in paths:
        expected = (0o777 if p.is_dir() else 0o666) & ~umask
        assert _mode(p) == expected, f"{p.name}: {oct(_mode(p))} != {oct(expected)}"
    assert sorted(os.listdir(tmp_path)) == [out.name]  # no temporaries left


@pytest.mark.parametrize("kind", ALL)
def test_replacing_gives_the_usual_mode_too(tmp_path, umask, kind):
    out = _write(kind, tmp_path, seed=1)
    if out.is_file():
        out.chmod(0o600)
    else:
        for p in out.iterdir():
            p.chmod(0o600)
    _write(kind, tmp_path, seed=2, overwrite=True)
    for p in [out, *out.rglob("*")]:
        assert _mode(p) == (0o777 if p.is_dir() else 0o666) & ~umask, p.name
    assert sorted(os.listdir(tmp_path)) == [out.name]


# ----------------------------------------------------------------- refusal


@pytest.mark.parametrize("kind", ["amber", "h5md", "vtk_export", "ingest", "system"])
def test_exporters_refuse_an_existing_target(tmp_path, kind):
    _write(kind, tmp_path, seed=1)
    before = _listing(tmp_path)
    with pytest.raises(FileExistsError):
        _write(kind, tmp_path, seed=2, overwrite=False)
    assert _listing(tmp_path) == before


@pytest.mark.parametrize("kind", sorted(OTHER_WRITERS))
def test_writers_without_overwrite_argument_still_replace(tmp_path, kind):
    out = _write(kind, tmp_path, seed=1)
    first = _listing(tmp_path)
    _write(kind, tmp_path, seed=2)
    if kind != "scene_save":  # the same scene twice: the same bytes
        assert _listing(tmp_path) != first
    assert sorted(os.listdir(tmp_path)) == [out.name]


def test_atomic_path_refuses_a_file_created_meanwhile(tmp_path):
    target = tmp_path / "a.txt"
    with pytest.raises(FileExistsError):
        with atomic_path(target) as tmp:
            tmp.write_text("mine")
            target.write_text("theirs")  # another writer wins the race
    assert target.read_text() == "theirs"
    assert os.listdir(tmp_path) == ["a.txt"]


def test_atomic_path_refuses_a_dangling_symlink(tmp_path):
    (tmp_path / "link").symlink_to(tmp_path / "nowhere")
    with pytest.raises(FileExistsError):
        with atomic_path(tmp_path / "link"):
            pass
    assert sorted(os.listdir(tmp_path)) == ["link"]


def test_atomic_path_needs_the_folder(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        with atomic_path(tmp_path / "no" / "a.txt"):
            pass


def test_atomic_path_suffix_and_hidden_name(tmp_path):
    with atomic_path(tmp_path / "m.vtu", suffix=".vtu") as tmp:
        assert tmp.parent == tmp_path
        assert tmp.name.startswith(".m.vtu.granxr-tmp-") and tmp.name.endswith(".vtu")
        assert tmp.exists() and _mode(tmp) == 0o600  # private while being written
        tmp.write_text("x")
    assert (tmp_path / "m.vtu").read_text() == "x"


def test_atomic_folder_rules(tmp_path, umask):
    target = tmp_path / "out"
    with atomic_folder(target) as tmp:
        (tmp / "a.vtu").write_text("1")
    assert _mode(target) == 0o777 & ~umask
    with pytest.raises(FileExistsError):
        with atomic_folder(target):
            pass
    (target / "notes.txt").write_text("mine")
    with pytest.raises(ExportError, match="notes.txt"):
        with atomic_folder(target, overwrite=True, replaceable=[".vtu"]):
            pass
    assert sorted(os.listdir(target)) == ["a.vtu", "notes.txt"]
    (tmp_path / "file").write_text("f")
    with pytest.raises(FileExistsError, match="not a folder"):
        with atomic_folder(tmp_path / "file", overwrite=True):
            pass
    assert sorted(os.listdir(tmp_path)) == ["file", "out"]


# ----------------------------------------------------------------- failures


@pytest.mark.parametrize("kind", sorted(WRITERS))
@pytest.mark.parametrize("existing", [False, True], ids=["fresh", "replace"])
def test_failure_midway_keeps_the_old_file(tmp_path, kind, existing):
    name, write = WRITERS[kind]
    if existing:
        _write(kind, tmp_path, seed=1)
    before = _listing(tmp_path)
    # synchronous: no dask task still running after the error (see the threads test below)
    with pytest.raises(Boom), dask.config.set(scheduler="synchronous"):
        write(_failing(_traj(2)), tmp_path / name, True)
    assert _listing(tmp_path) == before  # the old file (or nothing), and no temporary
    assert sorted(os.listdir(tmp_path)) == ([name] if existing else [])


_STRAGGLERS = """
import os, sys, time
import dask.array as dsa, numpy as np
import granxr
from granxr.io import system
from granxr.testing import make_trajectory

ds = make_trajectory(n_particles=6, n_frames=3, seed=2).chunk({"frame": 1})

def fail(block, block_info=None):
    if block_info[0]["chunk-location"][0] == 1:
        raise RuntimeError("boom")
    return block

ds["x"] = (("frame", "particle"), dsa.map_blocks(fail, ds.x.data, meta=np.empty((0, 0))))
folder = sys.argv[1]
for attempt in range(5):  # the leftover depends on thread timing
    sub = os.path.join(folder, str(attempt))
    os.mkdir(sub)
    try:
        system.to_netcdf(granxr.open_system(particles=ds), os.path.join(sub, "s.nc"))
    except RuntimeError:
        pass
    time.sleep(0.1)  # let the stragglers finish
    print(attempt, *os.listdir(sub))
"""


def test_system_failure_with_threads_leaves_no_temporary(tmp_path):
    # the default scheduler is threaded here; the NetCDF writer computes on the synchronous
    # one, so no write task is still running (and reopening the temporary) after the error.
    # In a child process: a straggling HDF5 write must not overlap other tests' HDF5 calls
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parents[1])}
    done = subprocess.run(
        [sys.executable, "-c", _STRAGGLERS, str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
        check=True,
    )
    assert done.stdout.split("\n")[:5] == [str(i) for i in range(5)], done.stdout


def test_write_atomic_failure_midway(tmp_path, monkeypatch):
    out = _write("write_atomic", tmp_path, seed=1)
    before = out.read_bytes()

    def fail(fd):
        raise Boom("fsync")

    monkeypatch.setattr(os, "fsync", fail)  # the text is written, not yet on disk
    with pytest.raises(Boom):
        write_atomic(out, "new text\n")
    assert out.read_bytes() == before and os.listdir(tmp_path) == [out.name]


def test_write_images_failure_midway(tmp_path, monkeypatch):
    from PIL import Image

    folder = _write("write_images", tmp_path, seed=1)
    before = _listing(folder)
    real_save = Image.Image.save
    calls = []

    def save(self, fp, *args, **kwargs):
        calls.append(1)
        if len(calls) == 2:  # the second image of the stack: half a file, then an error
            fp.write(b"\x89PNG partial")
            raise Boom("image 2")
        return real_save(self, fp, *args, **kwargs)

    monkeypatch.setattr(Image.Image, "save", save)
    with pytest.raises(Boom):
        write_images(_image(2), folder, format="png")
    after = _listing(folder)
    assert sorted(after) == sorted(before)  # no temporary; the second image is the old one
    assert after["slice_0001.png"] == before["slice_0001.png"]


@pytest.mark.parametrize("kind", ALL)
def test_failure_just_before_the_rename(tmp_path, monkeypatch, kind):
    # every writer has written its whole temporary when the mode is set: fail there
    _write(kind, tmp_path, seed=1)
    before = _listing(tmp_path)

    def fail():
        raise Boom("late")

    monkeypatch.setattr(_atomic, "default_file_mode", fail)
    monkeypatch.setattr(_atomic, "default_dir_mode", fail)
    with pytest.raises(Boom):
        _write(kind, tmp_path, seed=2, overwrite=True)
    assert _listing(tmp_path) == before
    assert len(os.listdir(tmp_path)) == 1


def test_keyboard_interrupt_removes_the_temporary(tmp_path):
    target = tmp_path / "a.txt"
    target.write_text("old")
    with pytest.raises(KeyboardInterrupt):
        with atomic_path(target, overwrite=True) as tmp:
            tmp.write_text("new")
            raise KeyboardInterrupt
    assert target.read_text() == "old" and os.listdir(tmp_path) == ["a.txt"]
    with pytest.raises(KeyboardInterrupt):
        with atomic_folder(tmp_path / "f") as tmp:
            (tmp / "x.vtu").write_text("1")
            raise KeyboardInterrupt
    assert os.listdir(tmp_path) == ["a.txt"]


def test_written_content_reads_back(tmp_path):
    # the switch kept what the writers write
    p = _write("write_vtk", tmp_path, seed=3)
    assert read_vtk(p).cell_data["wear"].tolist() == [3.0]
    assert _write("write_atomic", tmp_path, seed=4).read_text() == "variable a equal 4\n"


@pytest.mark.parametrize("writer", ["netcdf", "dump", "sidecar"])
def test_trajectory_writers_give_the_normal_mode(tmp_path, writer):
    import stat

    from granxr.io.dump import index as index_mod

    ds = granxr.testing.make_trajectory(5, 2, seed=0)
    old = os.umask(0o022)
    try:
        if writer == "netcdf":
            target = tmp_path / "t.nc"
            ds.gran.to_netcdf(target)
        else:
            target = tmp_path / "t.dump"
            ds.gran.to_dump(target)
        if writer == "sidecar":
            index_mod._MEMORY.clear()
            index_mod.index_file(target, refresh=True)
            target = Path(index_mod.sidecar_path(target))
    finally:
        os.umask(old)
    assert stat.S_IMODE(target.stat().st_mode) == 0o644
    assert not [p for p in tmp_path.iterdir() if "granxr-tmp" in p.name]


# ---------------------------------------------------------------- from the export atomic tests

EXPORT_WRITERS = {
    "amber": (write_amber, "t.nc"),
    "h5md": (to_h5md, "t.h5md"),
    "vtk": (to_vtk, "vtk"),
}


class ExportBoom(RuntimeError):
    pass


def _export_failing(bad_frame: int):
    """Trajectory whose x raises when frame ``bad_frame`` is computed."""
    ds = make_trajectory(n_particles=40, n_frames=5, seed=2).chunk({"frame": 1})

    def maybe_fail(block, block_info=None):
        if block_info[0]["chunk-location"][0] == bad_frame:
            raise ExportBoom(f"frame {bad_frame}")
        return block

    x = dsa.map_blocks(maybe_fail, ds.x.data, meta=np.empty((0, 0)))
    ds["x"] = (("frame", "particle"), x, ds.x.attrs)
    return ds


@pytest.mark.parametrize("kind", sorted(EXPORT_WRITERS))
def test_failure_midway_leaves_no_file(tmp_path, kind):
    writer, name = EXPORT_WRITERS[kind]
    with pytest.raises(ExportBoom):
        writer(_export_failing(3), tmp_path / name, progress=False)
    assert list(tmp_path.iterdir()) == []  # neither the target nor a temporary


@pytest.mark.parametrize("kind", sorted(EXPORT_WRITERS))
def test_failed_overwrite_keeps_the_old_export(tmp_path, kind):
    writer, name = EXPORT_WRITERS[kind]
    good = make_trajectory(n_particles=10, n_frames=2, seed=4)
    writer(good, tmp_path / name, progress=False)
    before = {p.relative_to(tmp_path): p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    with pytest.raises(ExportBoom):
        writer(_export_failing(2), tmp_path / name, progress=False, overwrite=True)
    after = {p.relative_to(tmp_path): p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    assert after == before


_KILLED_SCRIPT = textwrap.dedent(
    """
    import sys, time
    import dask, dask.array as dsa, numpy as np
    from granxr.testing import make_trajectory
    from granxr.io.export.amber import write_amber
    from granxr.io.export.h5md import to_h5md
    from granxr.io.vtk.write import to_vtk

    kind, target = sys.argv[1], sys.argv[2]
    writer = {"amber": write_amber, "h5md": to_h5md, "vtk": to_vtk}[kind]
    ds = make_trajectory(n_particles=40, n_frames=5, seed=2).chunk({"frame": 1})

    def stall(block, block_info=None):
        if block_info[0]["chunk-location"][0] == 3:
            print("stalling", flush=True)
            time.sleep(120)  # the parent kills us here, mid-write
        return block

    ds["x"] = (("frame", "particle"), dsa.map_blocks(stall, ds.x.data, meta=np.empty((0, 0))))
    with dask.config.set(scheduler="synchronous"):
        writer(ds, target, progress=False)
    """
)


@pytest.mark.parametrize("kind", sorted(EXPORT_WRITERS))
def test_killed_export_leaves_no_file(tmp_path, kind):
    _, name = EXPORT_WRITERS[kind]
    target = tmp_path / name
    proc = subprocess.Popen(
        [sys.executable, "-c", _KILLED_SCRIPT, kind, str(target)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": str(Path(__file__).parents[1])},
    )
    try:
        line = proc.stdout.readline()  # blocks until the writer is mid-way
        assert line.strip() == "stalling", proc.stderr.read()
        temporaries = list(tmp_path.glob(f".{name}.granxr-tmp-*"))
        assert temporaries, "the writer should be writing to a temporary name"
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=30)
        proc.stdout.close()
        proc.stderr.close()
    assert not target.exists()
    time.sleep(0.05)
    assert not target.exists()


@pytest.mark.parametrize("kind", sorted(EXPORT_WRITERS))
def test_without_time_or_box(tmp_path, kind):
    # no dt (no time coordinate) and no box: every writer still works
    writer, name = EXPORT_WRITERS[kind]
    ds = make_trajectory(n_particles=8, n_frames=2, seed=1, dt=None).drop_vars(["box_lo", "box_hi"])
    out = writer(ds, tmp_path / name, progress=False)
    assert out.exists()
    if kind == "h5md":
        from granxr.io.export.h5md import open_h5md

        xr.testing.assert_identical(open_h5md(out), ds)


@pytest.mark.parametrize("kind", sorted(EXPORT_WRITERS))
def test_progress_bar_can_be_shown_and_turned_off(tmp_path, kind, capsys):
    writer, name = EXPORT_WRITERS[kind]
    ds = make_trajectory(n_particles=5, n_frames=3, seed=0)
    writer(ds, tmp_path / f"on-{name}", progress=True)
    assert "3/3" in capsys.readouterr().err
    writer(ds, tmp_path / f"off-{name}", progress=False)
    assert capsys.readouterr().err == ""


@pytest.mark.parametrize("kind", sorted(EXPORT_WRITERS))
def test_empty_first_frame(tmp_path, kind):
    # LIGGGHTS runs often start with no particles (e.g. the meshGran tutorial)
    writer, name = EXPORT_WRITERS[kind]
    ds = make_trajectory(n_particles=3, n_frames=4, seed=0, insert_over_time=True)
    ds = ds.where(ds.frame > 0)  # frame 0: nobody
    for v in ("type", "ix", "iy", "iz"):
        ds[v] = ds[v].fillna(-2147483647).astype(np.int32)
    ds = ds.assign_coords(natoms=np.isfinite(ds.x).sum("particle"))
    ds["box_lo"], ds["box_hi"] = ds.box_lo.fillna(0.0), ds.box_hi.fillna(0.01)
    out = writer(ds, tmp_path / name, progress=False)
    if kind == "amber":
        import netCDF4

        with netCDF4.Dataset(out) as f:
            assert f["natoms"][:].tolist() == ds.natoms.values.tolist()
            assert (f["id"][0].mask).all()
        ovito_io = pytest.importorskip("ovito.io")
        pipeline = ovito_io.import_file(str(out))
        assert [pipeline.compute(k).particles.count for k in range(4)] == ds.natoms.values.tolist()
    elif kind == "h5md":
        from granxr.io.export.h5md import open_h5md

        np.testing.assert_array_equal(open_h5md(out).x.values, ds.x.values)
    else:
        from granxr.io.vtk.generic import read_vtk

        assert [b.data.n_points for b in read_vtk(out).blocks] == ds.natoms.values.tolist()


@pytest.mark.parametrize("kind", sorted(EXPORT_WRITERS))
def test_string_columns_are_skipped_with_a_warning(tmp_path, kind):
    writer, name = EXPORT_WRITERS[kind]
    ds = make_trajectory(n_particles=4, n_frames=2, seed=0)
    ds["element"] = (("frame", "particle"), np.full((2, 4), "Si"))
    with pytest.warns(UserWarning, match="element"):
        writer(ds, tmp_path / name, progress=False)


def test_amber_rejects_a_column_name_netcdf_cannot_store(tmp_path):
    from granxr.errors import ExportError

    ds = make_trajectory(n_particles=4, n_frames=2, seed=0).rename({"mass": "a/b"})
    with pytest.raises(ExportError, match="a/b"):
        write_amber(ds, tmp_path / "t.nc", progress=False)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("kind", sorted(EXPORT_WRITERS))
def test_dask_input_is_read_one_chunk_at_a_time(tmp_path, kind):
    writer, name = EXPORT_WRITERS[kind]
    blocks = []

    def record(block):
        blocks.append(block.shape)
        return block

    ds = make_trajectory(n_particles=30, n_frames=6, seed=3).chunk({"frame": 2})
    ds["x"] = (
        ("frame", "particle"),
        dsa.map_blocks(record, ds.x.data, meta=np.empty((0, 0))),
        ds.x.attrs,
    )
    writer(ds, tmp_path / name, progress=False)
    assert blocks == [(2, 30)] * 3  # each frame chunk computed once, never the whole array


# ---------------------------------------------------------------- from the reliability atomic tests

HELPER = Path(__file__).with_name("_writer_child.py")

# particles x frames per writer: big enough that a write takes a noticeable time here
SIZES = {
    "netcdf": (20000, 20),
    "convert": (0, 0),
    "amber": (20000, 30),
    "h5md": (20000, 40),
    "vtk": (10000, 20),
    "dump": (2000, 20),
    "system": (20000, 30),
    "ingest": (20000, 40),
    "sidecar": (0, 0),
    "deck": (1000, 1000),  # 1M lines of deck text (~25 MB)
}
TARGETS = {
    "netcdf": "out.nc",
    "convert": "out.nc",
    "amber": "out.amber.nc",
    "h5md": "out.h5md",
    "vtk": "out_vtk",
    "dump": "out.dump",
    "system": "system.nc",
    "ingest": "run.nc",
    "sidecar": None,
    "deck": "in.granxr",
}


class Helper:
    def __init__(self):
        self.proc = subprocess.Popen(
            [sys.executable, str(HELPER)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
            bufsize=1,
        )

    def start(self, **request) -> int:
        self.proc.stdin.write(json.dumps(request) + "\n")
        self.proc.stdin.flush()
        return json.loads(self.proc.stdout.readline())["pid"]

    def result(self) -> dict:
        return json.loads(self.proc.stdout.readline())

    def close(self):
        try:
            self.proc.stdin.write("\n")
            self.proc.stdin.flush()
        except OSError:
            pass
        self.proc.wait(timeout=10)
        self.proc.stdin.close()
        self.proc.stdout.close()


@pytest.fixture(scope="module")
def helper():
    h = Helper()
    yield h
    h.close()


@pytest.fixture(scope="module")
def source_dumps(tmp_path_factory):
    """Two different input dumps for ``granxr convert`` and index building (~1.6 MB each)."""
    folder = tmp_path_factory.mktemp("source")
    return [
        Path(
            granxr.testing.write_dump(
                granxr.testing.make_trajectory(n_particles=1000, n_frames=10, seed=seed),
                folder / f"source{seed}.dump",
            )
        )
        for seed in (1, 2)
    ]


def _snapshot(path: Path) -> dict[str, str] | None:
    """Hashes of a file, or of every file in a folder; None when absent."""
    if not path.exists():
        return None
    files = sorted(path.rglob("*")) if path.is_dir() else [path]
    return {
        str(f.relative_to(path)): hashlib.sha256(f.read_bytes()).hexdigest()
        for f in files
        if f.is_file()
    }


def _temporaries(folder: Path, before: set[str]) -> list[str]:
    return [name for name in os.listdir(folder) if name not in before]


def _kill_write(helper, writer, target: Path, seed: int, source: Path, kill_after=None):
    """Run one write; with ``kill_after`` (seconds after its temporary appears; for the index
    sidecar, after the start of index building), SIGKILL it.

    Returns (result, seconds from the temporary appearing to the end, killed while the
    temporary existed)."""
    folder = target.parent
    before = set(os.listdir(folder))
    if writer == "sidecar":
        before.discard(Path(sidecar_path(source)).name)
    n, f = SIZES[writer]
    pid = helper.start(
        writer=writer, target=str(target), seed=seed, particles=n, frames=f, source=str(source)
    )
    seen = None
    killed_mid_write = False
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        new = _temporaries(folder, before)
        if seen is None and new:
            seen = time.monotonic()
        if kill_after is not None and seen is not None and time.monotonic() >= seen + kill_after:
            killed_mid_write = bool(_temporaries(folder, before))
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                killed_mid_write = False
            break
        if not _alive(pid):  # it finished (the helper, its parent, reaps it)
            break
        time.sleep(0.002)
    result = helper.result()
    took = time.monotonic() - (seen if seen is not None else time.monotonic())
    return result, took, killed_mid_write


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_bytes().rsplit(b")", 1)[1].split()[0]
    except OSError:
        return False
    return state not in (b"Z", b"X")


def _target(writer: str, tmp_path: Path, source: Path) -> Path:
    if writer == "sidecar":
        return Path(sidecar_path(source))
    return tmp_path / TARGETS[writer]


def _leftovers_are_hidden(folder: Path, keep: set[str]):
    for name in os.listdir(folder):
        if name not in keep:
            assert name.startswith("."), f"a temporary under a visible name: {name}"


@pytest.mark.timeout(120)
@pytest.mark.parametrize("mode", ["replace", "fresh"])
@pytest.mark.parametrize("writer", sorted(SIZES))
def test_a_killed_writer_leaves_the_old_file_or_none(helper, source_dumps, tmp_path, writer, mode):
    # convert reads source 1 then source 2; index building works on a copy that then grows
    sources = {1: source_dumps[0], 2: source_dumps[1]}
    if writer == "sidecar":
        sources[1] = sources[2] = tmp_path / "source.dump"
        sources[1].write_bytes(source_dumps[0].read_bytes())
    target = _target(writer, tmp_path, sources[1])
    rng = np.random.default_rng(zlib.crc32(f"{writer}-{mode}".encode()))  # reproducible

    # a complete write: the old file, and how long writing takes
    result, took, _ = _kill_write(helper, writer, target, seed=1, source=sources[1])
    assert result == {"code": 0, "signal": None}, f"{writer}: the first write failed"
    old = _snapshot(target)
    assert old, f"{writer}: nothing was written"
    if mode == "fresh":
        if target.is_dir():
            import shutil

            shutil.rmtree(target)
        else:
            target.unlink()
        old = None
    keep = set(os.listdir(target.parent))

    killed = False
    for attempt in range(4):  # a kill can come too late on a fast write: try earlier
        fraction = rng.uniform(0.05, 0.9) / (2**attempt)
        if writer == "sidecar":  # the dump grows: the rebuilt index differs from the old one
            with open(sources[2], "ab") as fh:
                fh.write(source_dumps[1].read_bytes())
        seen = set(os.listdir(target.parent))
        result, _, mid = _kill_write(
            helper, writer, target, seed=2, source=sources[2], kill_after=fraction * took
        )
        left = [n for n in os.listdir(target.parent) if n not in seen | {target.name}]
        now = _snapshot(target)
        if result["signal"] == signal.SIGKILL and left:  # killed before its rename
            if now is None and old is not None and writer == "vtk":
                # killed between moving the old folder aside and moving the new one in:
                # the old export is intact under a hidden name
                pattern = f".{target.name}.granxr-old-*"
                aside = [p / target.name for p in target.parent.glob(pattern)]
                assert [_snapshot(p) for p in aside] == [old]
            else:
                assert now == old, f"{writer}: the target changed after a kill"
            killed = killed or mid
        elif result["signal"] == signal.SIGKILL and now == old:
            # killed before its temporary existed: index building scans first, then saves
            killed = killed or writer == "sidecar"
        else:  # it finished (perhaps killed just after its rename): a complete new file
            assert result["code"] in (0, None), result
            assert now is not None and now != old, f"{writer}: no new complete file"
            old = now
        if killed:
            break
    assert killed, f"{writer}: never killed while its temporary file existed"
    _leftovers_are_hidden(target.parent, keep | {target.name})
    # what is left behind is never mistaken for data
    if writer == "dump" and old is not None:
        ds = granxr.open_trajectory(str(tmp_path / "*.dump"), dt=1e-5)
        assert ds.attrs["source"] == str(target)
