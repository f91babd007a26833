"""Atomic writes (``granxr._atomic``) and the writers that use it: the usual file and folder
modes under any umask, nothing left behind, no clobbering without ``overwrite``, and the old
file kept when a write fails."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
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
from granxr.io.export.amber import write_amber
from granxr.io.export.h5md import to_h5md
from granxr.io.vtk.generic import read_vtk, write_vtk
from granxr.io.vtk.model import VTK_TRIANGLE, VTKData
from granxr.io.vtk.write import to_vtk
from granxr.simulation.ingest import ingest
from granxr.simulation.scene import example_scene, write_atomic
from granxr.testing import make_trajectory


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
        capture_output=True, text=True, timeout=120, env=env, check=True,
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
