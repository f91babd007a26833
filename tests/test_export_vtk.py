"""VTK export for ParaView: .vtu per frame + .pvd, read back with meshio and
granxr's own VTK readers."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import meshio
import numpy as np
import pytest
import xarray as xr

from granxr.errors import ExportError
from granxr.io.vtk.generic import read_vtk
from granxr.io.vtk.write import to_vtk
from granxr.testing import make_trajectory


@pytest.fixture
def growing():
    return make_trajectory(n_particles=25, n_frames=3, seed=11, insert_over_time=True)


def _frame(ds, k):
    fr = ds.isel(frame=k)
    keep = np.isfinite(fr.x.values)
    return fr.isel(particle=np.flatnonzero(keep))


def test_pvd_lists_frames_with_real_times(tmp_path, growing):
    pvd = to_vtk(growing, tmp_path / "out", progress=False)
    assert pvd == tmp_path / "out" / "particles.pvd"
    rows = ET.parse(pvd).getroot().find("Collection").findall("DataSet")
    assert [float(r.get("timestep")) for r in rows] == growing.time.values.tolist()
    assert [r.get("file") for r in rows] == [f"particles_{s}.vtu" for s in growing.timestep.values]
    names = sorted(p.name for p in pvd.parent.iterdir())
    assert [n for n in names if "boundingBox" in n] == [
        f"particles_boundingBox_{s}.vtr" for s in sorted(growing.timestep.values.astype(str))
    ]


@pytest.mark.parametrize("compress", [False, True])
def test_meshio_reads_every_frame(tmp_path, growing, compress):
    pvd = to_vtk(growing, tmp_path / "out", progress=False, compress=compress)
    for k, step in enumerate(growing.timestep.values):
        m = meshio.read(pvd.parent / f"particles_{step}.vtu")
        fr = _frame(growing, k)
        n = fr.sizes["particle"]
        assert m.points.shape == (n, 3) and m.points.dtype == np.float64
        np.testing.assert_array_equal(m.points, np.stack([fr.x, fr.y, fr.z], 1))
        assert m.cells[0].type == "vertex" and len(m.cells[0].data) == n
        np.testing.assert_array_equal(m.point_data["id"], fr.particle.values)
        np.testing.assert_array_equal(m.point_data["v"], np.stack([fr.vx, fr.vy, fr.vz], 1))
        np.testing.assert_array_equal(m.point_data["omega"][:, 2], fr.omegaz.values)
        np.testing.assert_array_equal(m.point_data["radius"], fr.radius.values)
        np.testing.assert_array_equal(m.point_data["type"], fr.type.values)
        assert m.point_data["type"].dtype == np.int32
        np.testing.assert_array_equal(m.field_data["TimeValue"].ravel(), [growing.time.values[k]])


def test_granxr_vtk_reader_reads_the_series(tmp_path, growing):
    from granxr.io.vtk.particles import open_vtk_trajectory

    pvd = to_vtk(growing, tmp_path / "out", progress=False)
    collection = read_vtk(pvd)
    assert collection.kind == "collection"
    assert [b.data.n_points for b in collection.blocks] == growing.natoms.values.tolist()
    back = open_vtk_trajectory(str(pvd.parent / "particles_*.vtu"), dt=1e-5, progress=False)
    for name in growing.variables:
        if (
            name in back.variables and growing[name].dtype.kind != "U"
        ):  # values; box from companions
            xr.testing.assert_allclose(back[name].astype(float), growing[name].astype(float))
    assert set(growing.data_vars) <= set(back.data_vars)


def test_triclinic_box_is_a_hexahedron(tmp_path):
    from granxr.io.vtk.particles import open_vtk_trajectory

    ds = make_trajectory(n_particles=5, n_frames=2, seed=1, tilt=(1e-3, 2e-4, -5e-4))
    pvd = to_vtk(ds, tmp_path / "tri", progress=False)
    box = read_vtk(pvd.parent / "particles_boundingBox_1000.vtu")
    assert box.cell_types.tolist() == [12]
    back = open_vtk_trajectory(str(pvd.parent / "particles_*.vtu"), progress=False)
    np.testing.assert_allclose(back.box_tilt.values, ds.box_tilt.values, atol=1e-15)
    np.testing.assert_allclose(back.box_hi.values, ds.box_hi.values)


def test_mesh_dataset_as_vtp(tmp_path):
    # a mesh Dataset as granxr.open_mesh gives it: two triangles over two frames
    pts = np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[1, 0, 0], [1, 1, 0], [0, 1, 0]]], float)
    points = np.stack([pts, pts + [0, 0, 0.5]])
    mesh = xr.Dataset(
        {
            "points": (("frame", "cell", "vertex", "spatial"), points),
            "wear": (("frame", "cell"), [[0.0, 1.0], [2.0, 3.0]]),
            "v": (("frame", "cell", "spatial"), np.ones((2, 2, 3))),
            "temperature": (("frame", "cell", "vertex"), np.arange(12.0).reshape(2, 2, 3)),
        },
        coords={"timestep": ("frame", [0, 500]), "time": ("frame", [0.0, 5e-3])},
    )
    pvd = to_vtk(mesh, tmp_path / "mesh", progress=False)
    assert pvd.name == "mesh.pvd"
    data = read_vtk(pvd.parent / "mesh_500.vtp")
    assert data.kind == "polydata" and data.cell_types.tolist() == [5, 5]
    np.testing.assert_array_equal(data.points, points[1].reshape(-1, 3))
    np.testing.assert_array_equal(data.cell_data["wear"], [2.0, 3.0])
    np.testing.assert_array_equal(data.cell_data["v"], np.ones((2, 3)))
    np.testing.assert_array_equal(data.point_data["temperature"], np.arange(6.0, 12.0))
    rows = ET.parse(pvd).getroot().find("Collection").findall("DataSet")
    assert [float(r.get("timestep")) for r in rows] == [0.0, 5e-3]


def test_folder_rules(tmp_path, growing):
    target = tmp_path / "out"
    to_vtk(growing, target, progress=False)
    with pytest.raises(FileExistsError):
        to_vtk(growing, target, progress=False)
    to_vtk(growing.isel(frame=[0]), target, progress=False, overwrite=True)
    assert len(list(target.glob("particles_*.vtu"))) == 1  # the old frames are gone
    (target / "notes.txt").write_text("mine")
    with pytest.raises(ExportError, match="notes.txt"):
        to_vtk(growing, target, progress=False, overwrite=True)
    assert (target / "notes.txt").read_text() == "mine"
    empty = tmp_path / "empty"
    empty.mkdir()
    to_vtk(growing, empty, progress=False)  # an existing empty folder is fine
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty", "out"]  # no temporaries


def test_bad_input(tmp_path, growing):
    with pytest.raises(ExportError, match="positions"):
        to_vtk(growing.drop_vars(["x"]), tmp_path / "a", progress=False)
    with pytest.raises(ExportError, match="stem"):
        to_vtk(growing, tmp_path / "b", name="a/b", progress=False)
    assert not list(tmp_path.iterdir())


def test_accessor(tmp_path, growing):
    pvd = growing.gran.to_vtk(tmp_path / "acc", progress=False)
    assert pvd.exists() and len(list(pvd.parent.glob("particles_*.vtu"))) == 3


def test_real_stl_mesh_as_vtp(tmp_path, data_dir):
    import granxr

    mesh = granxr.open_mesh(data_dir / "export" / "mesh.stl")  # the meshGran tutorial's wall
    pvd = to_vtk(mesh, tmp_path / "wall", progress=False)
    data = read_vtk(pvd.parent / "mesh_0.vtp")
    assert data.n_cells == mesh.sizes["cell"] == 92
    np.testing.assert_array_equal(data.cell_array(), np.arange(3 * 92).reshape(92, 3))
    np.testing.assert_array_equal(data.points, mesh.points.values.reshape(-1, 3))
    np.testing.assert_array_equal(data.cell_data["area"], mesh.area.values)
    np.testing.assert_array_equal(data.cell_data["normal"], mesh.normal.values)
    back = granxr.open_mesh(pvd.parent / "mesh_0.vtp")  # granxr's mesh reader takes it back
    np.testing.assert_allclose(back.area.values, mesh.area.values)
