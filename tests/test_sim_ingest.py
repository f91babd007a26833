"""ingest(): a real run into one NetCDF file with groups, streamed and atomic."""

from pathlib import Path

import dask.array as da
import numpy as np
import pytest
import xarray as xr

import granxr
from granxr.errors import ExportError
from granxr.simulation.ingestion import ingest, run_sources
from granxr.simulation.scene import Mesh, Output, Stage, example_scene

DATA = Path(__file__).parent / "data" / "sim"


def settling_scene():
    scene = example_scene(
        meshes=(Mesh("disc", str(DATA / "face.stl"), scale=0.3),),
        stages=(
            Stage("insert", 3000, outputs=(Output("particles", 1000),), name="fill"),
            Stage("settle", 6000, name="settle", outputs=(
                Output("particles", 1000), Output("contacts", 2000),
                Output("mesh", 3000, fields=("id", "area")),
            )),
        ),
    )  # fmt: skip
    # dissipative and dense enough that grains rest on each other; inserted below the disc
    # (z = 22.5 mm): grains inserted across it are lost, and the run would not be ok
    # (e = 0.3: at e = 0.2 the scene's dt = 1e-5 s is past the 1e-2 restitution-error limit)
    scene = scene.replace_path("species[0].material.restitution", 0.3)
    scene = scene.replace_path("insertion.region.hi", (0.008, 0.008, 0.02))
    return scene.replace_path("insertion.count", 200)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    from granxr.simulation import run

    workdir = tmp_path_factory.mktemp("ingest") / "settle"
    run(settling_scene(), workdir, progress=False)
    return workdir


@pytest.mark.liggghts
def test_ingest_a_run(run_dir, tmp_path):
    sources = run_sources(run_dir)
    # the settle stage continues the fill stage's dumps (one file each, no repeated step)
    assert [p.name for p in sources["particles"]] == ["particles_fill.dump"]
    assert [p.name for p in sources["contacts"]] == ["contacts_settle.local"]
    out = ingest(run_dir, tmp_path / "run.nc", progress=False)
    assert [p.name for p in tmp_path.iterdir()] == ["run.nc"]  # no temporary left behind
    tree = xr.open_datatree(out)
    assert set(tree.children) == {"particles", "meshes", "contacts", "log", "alignment"}
    assert "scene_toml" in tree.attrs and 'name = "grain"' in tree.attrs["scene_toml"]

    parts = tree["particles"].ds
    ref = granxr.open_trajectory([str(p) for p in sources["particles"]])
    assert parts.sizes == ref.sizes and parts.sizes["frame"] == 10
    assert list(parts.timestep.values) == list(range(0, 9001, 1000))
    assert "timestep" in parts.coords and "time" in parts.coords
    for name in ("x", "z", "vx", "radius", "mass"):
        np.testing.assert_array_equal(parts[name].values, ref[name].values)
    # integers stay integers (read back with the default decoding too: no _FillValue
    # attribute, netCDF's default fill is the CF fill), absent particles carry the fill
    assert parts["type"].dtype == ref["type"].dtype == np.int32
    np.testing.assert_array_equal(parts["type"].values, ref["type"].values)
    raw = xr.open_datatree(out, mask_and_scale=False)["particles"].ds
    assert "_FillValue" not in raw["type"].attrs

    contacts = tree["contacts"].ds
    ref_c = granxr.open_contacts([str(p) for p in sources["contacts"]], deck=str(sources["deck"]))
    assert contacts.sizes["contact"] == ref_c.sizes["contact"] > 0  # no repeated step here
    np.testing.assert_array_equal(contacts["i"].values, ref_c["i"].values)
    np.testing.assert_allclose(contacts["overlap"].values, ref_c["overlap"].values)
    assert (contacts["overlap"].values > 0).all()

    mesh = tree["meshes/walls"].ds
    assert mesh.sizes["cell"] == 24 and mesh.sizes["frame"] == 3

    log = tree["log"].ds
    assert int(log["Atoms"].values[-1]) == parts.sizes["particle"] > 100
    assert int(log["step"].values[-1]) == 9000


@pytest.mark.liggghts
def test_run_result_open_and_cli_ingest(run_dir, tmp_path, capsys):
    from granxr.cli import main

    assert main(["ingest", str(run_dir), str(tmp_path / "cli.nc"), "--no-progress"]) == 0
    assert "cli.nc" in capsys.readouterr().out
    assert xr.open_datatree(tmp_path / "cli.nc")["particles"].sizes["frame"] == 10
    assert main(["ingest", str(run_dir), str(tmp_path / "cli.nc"), "--no-progress"]) == 1
    assert "exists" in capsys.readouterr().err


def test_ingest_refuses_to_overwrite_and_is_atomic(tmp_path):
    parts = granxr.testing.make_trajectory(n_particles=30, n_frames=5, seed=3)
    out = ingest({"particles": parts}, tmp_path / "a.nc", progress=False)
    before = out.read_bytes()
    with pytest.raises(FileExistsError, match="exists; pass overwrite=True"):
        ingest({"particles": parts}, out, progress=False)
    # a source that fails half-way: the old file stays, no temporary is left
    boom = parts.copy()
    bad = da.from_array(parts["x"].values, chunks=(1, -1)).map_blocks(_fail_on_frame_3, dtype=float)
    boom["x"] = (parts["x"].dims, bad)
    with pytest.raises(RuntimeError, match="disk full"):
        ingest({"particles": boom}, out, overwrite=True, progress=False)
    assert out.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["a.nc"]
    back = xr.open_datatree(out)["particles"].ds
    np.testing.assert_array_equal(back["x"].values, parts["x"].values)
    with pytest.raises(ExportError, match="does not exist"):
        ingest(tmp_path / "nope", tmp_path / "b.nc")


def test_repeated_steps_are_written_once(tmp_path):
    a = granxr.testing.make_trajectory(n_particles=10, n_frames=3, seed=1)
    b = a.isel(frame=[2]).assign_coords(frame=[3])
    both = xr.concat([a, b], dim="frame")  # step 2000 twice (a stage boundary)
    back = xr.open_datatree(ingest({"particles": both}, tmp_path / "d.nc", progress=False))
    parts = back["particles"].ds
    assert list(parts.timestep.values) == [0, 1000, 2000] and list(parts.frame.values) == [0, 1, 2]


def _fail_on_frame_3(block, block_info=None):
    if block_info[0]["chunk-location"][0] == 3:
        raise RuntimeError("disk full")
    return block
