"""Every exporter writes atomically: a failure or a kill midway leaves nothing
under the target name, and an existing target survives a failed overwrite."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import dask.array as dsa
import numpy as np
import pytest
import xarray as xr

from granxr.io.export.amber import write_amber
from granxr.io.export.h5md import to_h5md
from granxr.io.vtk.write import to_vtk
from granxr.testing import make_trajectory

WRITERS = {
    "amber": (write_amber, "t.nc"),
    "h5md": (to_h5md, "t.h5md"),
    "vtk": (to_vtk, "vtk"),
}


class Boom(RuntimeError):
    pass


def _failing(bad_frame: int):
    """Trajectory whose x raises when frame ``bad_frame`` is computed."""
    ds = make_trajectory(n_particles=40, n_frames=5, seed=2).chunk({"frame": 1})

    def maybe_fail(block, block_info=None):
        if block_info[0]["chunk-location"][0] == bad_frame:
            raise Boom(f"frame {bad_frame}")
        return block

    x = dsa.map_blocks(maybe_fail, ds.x.data, meta=np.empty((0, 0)))
    ds["x"] = (("frame", "particle"), x, ds.x.attrs)
    return ds


@pytest.mark.parametrize("kind", sorted(WRITERS))
def test_failure_midway_leaves_no_file(tmp_path, kind):
    writer, name = WRITERS[kind]
    with pytest.raises(Boom):
        writer(_failing(3), tmp_path / name, progress=False)
    assert list(tmp_path.iterdir()) == []  # neither the target nor a temporary


@pytest.mark.parametrize("kind", sorted(WRITERS))
def test_failed_overwrite_keeps_the_old_export(tmp_path, kind):
    writer, name = WRITERS[kind]
    good = make_trajectory(n_particles=10, n_frames=2, seed=4)
    writer(good, tmp_path / name, progress=False)
    before = {p.relative_to(tmp_path): p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    with pytest.raises(Boom):
        writer(_failing(2), tmp_path / name, progress=False, overwrite=True)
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


@pytest.mark.parametrize("kind", sorted(WRITERS))
def test_killed_export_leaves_no_file(tmp_path, kind):
    _, name = WRITERS[kind]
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


@pytest.mark.parametrize("kind", sorted(WRITERS))
def test_without_time_or_box(tmp_path, kind):
    # no dt (no time coordinate) and no box: every writer still works
    writer, name = WRITERS[kind]
    ds = make_trajectory(n_particles=8, n_frames=2, seed=1, dt=None).drop_vars(["box_lo", "box_hi"])
    out = writer(ds, tmp_path / name, progress=False)
    assert out.exists()
    if kind == "h5md":
        from granxr.io.export.h5md import open_h5md

        xr.testing.assert_identical(open_h5md(out), ds)


@pytest.mark.parametrize("kind", sorted(WRITERS))
def test_progress_bar_can_be_shown_and_turned_off(tmp_path, kind, capsys):
    writer, name = WRITERS[kind]
    ds = make_trajectory(n_particles=5, n_frames=3, seed=0)
    writer(ds, tmp_path / f"on-{name}", progress=True)
    assert "3/3" in capsys.readouterr().err
    writer(ds, tmp_path / f"off-{name}", progress=False)
    assert capsys.readouterr().err == ""


@pytest.mark.parametrize("kind", sorted(WRITERS))
def test_empty_first_frame(tmp_path, kind):
    # LIGGGHTS runs often start with no particles (e.g. the meshGran tutorial)
    writer, name = WRITERS[kind]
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


@pytest.mark.parametrize("kind", sorted(WRITERS))
def test_string_columns_are_skipped_with_a_warning(tmp_path, kind):
    writer, name = WRITERS[kind]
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


@pytest.mark.parametrize("kind", sorted(WRITERS))
def test_dask_input_is_read_one_chunk_at_a_time(tmp_path, kind):
    writer, name = WRITERS[kind]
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
