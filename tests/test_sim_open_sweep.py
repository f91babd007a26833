"""open_sweep: a real tiny LIGGGHTS sweep as one DataTree with the parameters as dims."""

from __future__ import annotations

import dask.array as da
import numpy as np
import pytest
import xarray as xr

import granxr
from granxr.conventions import INT_FILL
from granxr.errors import SweepError
from granxr.simulation import open_sweep, sweep
from granxr.simulation.results import SWEEP_FILE
from granxr.simulation.scene import example_scene

pytestmark = pytest.mark.liggghts

GRID = {"species[0].material.restitution": [0.5, 0.9], "seed": [1, 2]}


@pytest.fixture(scope="module")
def grid_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("grid")
    tree = sweep(example_scene(), GRID, root=root, progress=False)
    assert [str(s) for s in tree.ds.status.values] == ["ok"] * 4
    return root


def _run_particles(root, name):
    return granxr.open_trajectory(str(root / name / "post" / "particles_fill.dump"))


def test_grid_unstacks_to_one_dim_per_parameter(grid_root):
    tree = open_sweep(grid_root)
    assert dict(tree.ds.sizes) == {"restitution": 2, "seed": 2}
    assert tree.ds.restitution.values.tolist() == [0.5, 0.9]
    assert tree.ds.seed.values.tolist() == [1, 2]
    assert str(tree.ds.name.sel(restitution=0.9, seed=1).item()) == "restitution=0.9_seed=1"
    assert tree["particles"].ds.vz.dims == ("restitution", "seed", "frame", "particle")
    assert tree["log"].ds.KinEng.dims == ("restitution", "seed", "step")
    assert tree["final"].ds.KinEng.dims == ("restitution", "seed")


def test_each_cell_holds_that_runs_data(grid_root):
    tree = open_sweep(grid_root)
    parts = tree["particles"].ds
    for e in (0.5, 0.9):
        for seed in (1, 2):
            name = f"restitution={e}_seed={seed}"
            direct = _run_particles(grid_root, name)
            cell = parts.sel(restitution=e, seed=seed)
            for var in ("z", "vz", "radius"):
                got = cell[var].sel(particle=direct.particle).values
                np.testing.assert_array_equal(got, direct[var].values)
            log = granxr.read_log(grid_root / name / "log.liggghts")
            np.testing.assert_array_equal(
                tree["log"].ds.KinEng.sel(restitution=e, seed=seed).values, log.KinEng.values
            )
            assert tree["final"].ds.KinEng.sel(restitution=e, seed=seed) == log.KinEng[-1]
    # the runs differ: the stack did not repeat one run
    vz = parts.vz.isel(frame=-1).values
    assert not np.array_equal(vz[0, 0], vz[1, 0])


def test_particles_stay_lazy(grid_root):
    parts = open_sweep(grid_root)["particles"].ds
    for var in ("x", "vz", "type"):
        assert isinstance(parts[var].data, da.Array)
    assert parts["type"].dtype == np.int32  # ints stay ints


def test_one_call_sel_and_plot(grid_root):
    import matplotlib

    matplotlib.use("Agg")
    tree = open_sweep(grid_root)
    ke = tree["log"].ds.KinEng.sel(seed=1)
    lines = ke.plot.line(x="step", hue="restitution")
    assert len(lines) == 2


def test_ragged_particle_counts_and_frames(tmp_path):
    params = {"insertion.count": [30, 50], "stages[0].steps": [1000, 2000]}
    sweep(example_scene(), params, root=tmp_path, progress=False)
    parts = open_sweep(tmp_path)["particles"].ds
    assert dict(parts.sizes)["particle"] == 50
    assert dict(parts.sizes)["frame"] == 5  # 2000 steps, a frame every 500
    for count in (30, 50):
        for steps in (1000, 2000):
            cell = parts.sel(count=count, steps=steps)
            frames = steps // 500 + 1
            present = cell.vz.notnull().sum("particle").values
            assert present[frames - 1] == count
            assert (present[frames:] == 0).all()  # padded frames: NaN
            types = cell.type.isel(frame=frames - 1).values
            assert (types != INT_FILL).sum() == count
            assert (types[types != INT_FILL] == 1).all()
    assert parts.type.dtype == np.int32
    assert parts.type.encoding["_FillValue"] == INT_FILL


def test_zip_sweep_keeps_run_dim_with_sel(tmp_path):
    params = {"seed": [1, 2], "species[0].material.friction": [0.3, 0.6]}
    sweep(example_scene(), params, mode="zip", root=tmp_path, progress=False)
    tree = open_sweep(tmp_path)
    assert dict(tree.ds.sizes) == {"run": 2}
    assert str(tree.ds.name.sel(friction=0.6).item()) == "seed=2_friction=0.6"
    direct = _run_particles(tmp_path, "seed=2_friction=0.6")
    got = tree["particles"].ds.z.sel(friction=0.6).squeeze()
    np.testing.assert_array_equal(got.sel(particle=direct.particle).values, direct.z.values)


def test_cli_ingest_of_a_sweep_root(grid_root, tmp_path):
    from granxr.cli import main

    out = tmp_path / "sweep.nc"
    assert main(["ingest", str(grid_root), str(out), "--no-progress"]) == 0
    back = xr.open_datatree(out)
    tree = open_sweep(grid_root)
    assert back["particles"].ds.vz.dims == ("restitution", "seed", "frame", "particle")
    np.testing.assert_array_equal(back["particles"].ds.vz.values,
                                  tree["particles"].ds.vz.values)  # fmt: skip
    assert back["particles"].ds.type.dtype == np.int32
    assert main(["ingest", str(grid_root), str(out), "--no-progress"]) == 1  # exists


def test_no_saved_sweep_is_an_error(tmp_path):
    with pytest.raises(SweepError, match=SWEEP_FILE):
        open_sweep(tmp_path)


def test_saved_tree_is_the_sweep_result(grid_root):
    saved = xr.open_datatree(grid_root / SWEEP_FILE)
    assert saved.ds.sizes["run"] == 4
    assert {str(s) for s in saved.ds.status.values} == {"ok"}
    assert sorted(str(n) for n in saved.ds.name.values) == sorted(
        f"restitution={e}_seed={s}" for e in (0.5, 0.9) for s in (1, 2)
    )
