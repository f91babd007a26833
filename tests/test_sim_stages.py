"""Stages: their kinds control insertion, and every stage's particle output is opened and
ingested, text dumps and VTK series alike (issue 14, item 10)."""

from __future__ import annotations

import glob

import numpy as np
import pytest
import xarray as xr

import granxr
from granxr.errors import ConcatError, DeckValueError
from granxr.simulation.scene import Output, Stage, example_scene

FULL = ("id", "type", "x", "y", "z", "vx", "vy", "vz", "radius")


def stages_scene(*stages):
    return example_scene(stages=stages)


def _lines(deck: str) -> list[str]:
    return deck.splitlines()


def test_insertion_starts_with_the_first_insert_stage():
    deck = stages_scene(
        Stage("settle", 1000, outputs=(Output("particles", 500),), name="pre"),
        Stage("insert", 1000, name="fill"),
        Stage("insert", 1000, name="more"),
        Stage("run", 1000, name="flow"),
    ).to_deck()
    lines = _lines(deck)
    fix_ins = [i for i, line in enumerate(lines) if line.startswith("fix ins ")]
    region = [i for i, line in enumerate(lines) if line.startswith("region insertion_region")]
    assert len(fix_ins) == 1 and region == [fix_ins[0] - 1]
    header = {line: i for i, line in enumerate(lines) if line.startswith("# stage ")}
    runs = [i for i, line in enumerate(lines) if line.startswith("run ")]
    # after the settle stage's run, inside the first insert stage, before its run
    assert runs[0] < header["# stage fill: insert, 1000 steps"] < fix_ins[0] < runs[1]
    assert lines.index("unfix ins") == runs[2] + 1  # after the last insert stage
    # the particle templates, distribution and integration stay in the particles section
    assert lines.index("fix integrate all nve/sphere") < runs[0]
    assert lines.index("fix integrate all nve/sphere") < fix_ins[0]


def test_insert_first_keeps_the_insertion_in_the_particles_section():
    lines = _lines(example_scene().to_deck())
    fix_ins = next(i for i, line in enumerate(lines) if line.startswith("fix ins "))
    assert fix_ins < lines.index("fix integrate all nve/sphere") < lines.index("run 3000")
    assert "# insertion starts with this stage" not in lines


@pytest.mark.parametrize(
    ("stages", "match"),
    [
        ((Stage("settle", 10, name="a"), Stage("run", 10, name="b")), r"no stage has kind"),
        ((Stage("run", 10),), r"stages: stage0"),
        (
            (Stage("insert", 10, name="a"), Stage("settle", 10, name="b"),
             Stage("insert", 10, name="c")),
            r"stage 'b' \(settle\) lies between the insert stages 'a' and 'c'",
        ),
        (
            (Stage("settle", 10, name="a"), Stage("insert", 10, name="b"),
             Stage("run", 10, name="c"), Stage("run", 10, name="d"),
             Stage("insert", 10, name="e")),
            r"stage 'c' \(run\) lies between the insert stages 'b' and 'e'",
        ),
    ],
)  # fmt: skip
def test_stages_that_cannot_be_written_faithfully(stages, match):
    with pytest.raises(DeckValueError, match=match):
        stages_scene(*stages).to_deck()


# --------------------------------------------------------------------------- real LIGGGHTS


def _run(scene, workdir):
    from granxr.simulation import run

    result = run(scene, workdir, progress=False)
    assert result.status == "ok", result.error
    return result


@pytest.mark.liggghts
def test_settle_then_insert_inserts_only_in_the_insert_stage(tmp_path):
    # stage 1 (settle) writes a text dump, stage 2 (insert) a VTK series
    scene = stages_scene(
        Stage("settle", 1000, outputs=(Output("particles", 500, columns=FULL),), name="pre"),
        Stage("insert", 1000, outputs=(Output("particles", 500, columns=FULL, format="vtk"),),
              name="fill"),
    )  # fmt: skip
    result = _run(scene, tmp_path)
    atoms = result.atoms
    assert atoms.sel(step=slice(0, 1000)).values.tolist() == [0] * 11  # nothing yet
    assert int(atoms.sel(step=2000)) == 50 and result.inserted == 50
    ds = result.open()["particles"].ds
    # the settle stage's (empty) text frames, then the insert stage's VTK frames, step 1000
    # (written by both) once
    assert ds.timestep.values.tolist() == [0, 500, 1000, 1500, 2000]
    assert ds.natoms.values.tolist() == [0, 0, 0, 50, 50]
    assert ds.sizes["particle"] == 50


@pytest.fixture(scope="module")
def text_then_vtk(tmp_path_factory):
    """A real run: stage 1 writes a text dump, stage 2 the same columns as VTK."""
    scene = stages_scene(
        Stage("insert", 1000, outputs=(Output("particles", 250, columns=FULL),), name="fill"),
        Stage("run", 1000, outputs=(Output("particles", 250, columns=FULL, format="vtk"),),
              name="flow"),
    )  # fmt: skip
    return _run(scene, tmp_path_factory.mktemp("stages") / "run")


@pytest.mark.liggghts
def test_text_then_vtk_outputs_are_one_trajectory(text_then_vtk):
    result = text_then_vtk
    post = result.workdir / "post"
    text = granxr.open_trajectory(str(post / "particles_fill.dump")).load()
    vtk = granxr.open_trajectory(sorted(glob.glob(str(post / "particles_flow_*.vtk")))).load()
    assert text.timestep.values.tolist() == [0, 250, 500, 750, 1000]
    assert vtk.timestep.values.tolist() == [1000, 1250, 1500, 1750, 2000]
    # the step both stages wrote is the same state of the same particles (the text dump has
    # 6 significant digits, VTK float32 points)
    for name in ("z", "vx"):
        np.testing.assert_allclose(vtk[name].isel(frame=0), text[name].isel(frame=-1), rtol=1e-5)
    ds = result.open()["particles"].ds.load()
    assert ds.timestep.values.tolist() == [0, 250, 500, 750, 1000, 1250, 1500, 1750, 2000]
    assert ds.sizes["particle"] == 50 and ds.type.dtype == text.type.dtype
    for name in ("x", "vz", "radius", "type"):
        np.testing.assert_array_equal(ds[name].isel(frame=slice(0, 5)), text[name])
        np.testing.assert_array_equal(ds[name].isel(frame=slice(5, None)),
                                      vtk[name].isel(frame=slice(1, None)))  # fmt: skip
    assert ds.time.values == pytest.approx(ds.timestep.values * 1e-5)


@pytest.mark.liggghts
def test_text_then_vtk_outputs_are_all_ingested(text_then_vtk, tmp_path):
    from granxr.simulation.ingestion import ingest

    out = ingest(text_then_vtk.workdir, tmp_path / "run.nc")
    saved = xr.open_datatree(out)["particles"].ds
    assert saved.timestep.values.tolist() == [0, 250, 500, 750, 1000, 1250, 1500, 1750, 2000]
    assert int(saved.natoms.values[-1]) == 50
    assert bool(np.isfinite(saved.z.isel(frame=-1)).all())


@pytest.mark.liggghts
def test_outputs_with_other_columns_are_an_error_naming_both(tmp_path):
    scene = stages_scene(
        Stage("insert", 500, outputs=(Output("particles", 250, columns=FULL),), name="fill"),
        Stage("run", 500, outputs=(Output("particles", 250, format="vtk",
                                          columns=("id", "type", "x", "y", "z")),), name="flow"),
    )  # fmt: skip
    result = _run(scene, tmp_path)
    with pytest.raises(ConcatError, match=r"particles_fill\.dump \(dump\) and .*particles_flow_"
                                          r"500\.vtk \(vtk-particles\).*'radius'"):  # fmt: skip
        result.open()
