"""granxr.open_mesh, the STL reader, and wall force / pressure."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import xarray as xr

import granxr
from granxr.analysis.walls import mean_pressure, wall_force
from granxr.conventions import INT_FILL
from granxr.errors import STLFormatError, VTKFormatError
from granxr.io.mesh import _assemble, _from_vtk, triangle_geometry
from granxr.io.stl import read_stl
from granxr.io.vtk.generic import read_vtk, write_vtk
from granxr.io.vtk.model import VTKBlock, VTKData

DATA = Path(__file__).parent / "data" / "vtk"


def _mesh(triangles, **cell_data) -> VTKData:
    tri = np.asarray(triangles, np.float32)
    n = tri.shape[0]
    return VTKData(
        kind="polydata",
        path="",
        points=tri.reshape(-1, 3),
        connectivity=np.arange(3 * n),
        offsets=np.arange(0, 3 * n + 1, 3),
        cell_types=np.full(n, 5, np.uint8),
        cell_data=cell_data,
    )


def test_inclined_triangle_area_and_normal_are_3d():
    # a right triangle with legs 2 (along x) and 2 (along y' inclined 60 degrees from xy)
    c, s = np.cos(np.pi / 3), np.sin(np.pi / 3)
    tri = np.array([[0, 0, 0], [2, 0, 0], [0, 2 * c, 2 * s]])
    area, normal = triangle_geometry(tri)
    assert area == pytest.approx(2.0)  # the xy projection would give 2 * cos 60 = 1
    np.testing.assert_allclose(normal, [0, -s, c], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(normal), 1.0)


def test_open_mesh_area_matches_exact_values(tmp_path):
    c, s = np.cos(np.pi / 3), np.sin(np.pi / 3)
    tris = [[[0, 0, 0], [2, 0, 0], [0, 2 * c, 2 * s]], [[0, 0, 1], [0, 3, 1], [0, 0, 5]]]
    write_vtk(tmp_path / "w_10.vtk", _mesh(tris))
    ds = granxr.open_mesh(tmp_path / "w_10.vtk")
    np.testing.assert_allclose(ds.area.values, [2.0, 6.0], rtol=1e-6)
    np.testing.assert_allclose(ds.normal.values[1], [1, 0, 0], atol=1e-7)  # (0,3,0) x (0,0,4)
    assert ds.timestep.values.tolist() == [10]


def test_chute_wall_force_equals_liggghts_thermo_output():
    ds = granxr.open_mesh(DATA / "chute_wear/post/meshall_*.vtk")
    assert {"stress", "meshid", "owner", "wear", "liggghts_area"} <= set(ds.data_vars)
    np.testing.assert_allclose(ds.area.values, ds.liggghts_area.values[0], rtol=1e-5)
    force = ds.gran.wall_force()
    assert force.dims == ("frame", "spatial")
    # f_cad[1..3] of `fix mesh/surface/stress` printed by thermo at step 100000
    log = (DATA / "chute_wear/log.liggghts").read_text().splitlines()
    row = next(line.split() for line in log if line.split()[:1] == ["100000"])
    np.testing.assert_allclose(force.values[0], [float(v) for v in row[4:7]], rtol=1e-6)
    p = ds.gran.mean_pressure()
    area = ds.area.values
    expected = (ds.normal_stress_average.values[0] * area).sum() / area.sum()
    assert float(p[0]) == pytest.approx(expected)


def test_series_static_mesh_and_interpolated_point_data():
    ds = granxr.open_mesh(DATA / "chute_wear/post/meshinterp_100000.vtk")
    assert ds.normal_stress_average.dims == ("frame", "cell", "vertex")
    assert ds.sizes["cell"] == 1616 and ds.points.dims == ("cell", "vertex", "spatial")
    assert ds.attrs["mesh_motion"] == "static"
    faces = granxr.open_mesh(DATA / "chute_wear/post/meshall_100000.vtk")
    # interpolated vertex values smooth the face values but keep the overall level
    assert float(ds.gran.mean_pressure()[0]) == pytest.approx(
        float(faces.gran.mean_pressure()[0]), rel=0.2
    )
    np.testing.assert_allclose(ds.points.values, faces.points.values)


def test_triangles_back_in_stl_order_by_meshid(tmp_path):
    rng = np.random.default_rng(3)
    tris = rng.random((6, 3, 3))
    order = rng.permutation(6)  # as an MPI run writes them, grouped by owner
    for step in (5, 15):
        write_vtk(
            tmp_path / f"m_{step}.vtk",
            _mesh(tris[order], meshid=order.astype(np.int32), wear=order * 1.0 + step),
        )
    ds = granxr.open_mesh(str(tmp_path / "m_*.vtk"))
    np.testing.assert_allclose(ds.points.values, tris.astype(np.float32), rtol=1e-7)
    assert ds.meshid.values.tolist() == [list(range(6))] * 2
    assert ds.wear.values[1].tolist() == [i + 15.0 for i in range(6)]


def test_vtm_mesh_blocks_in_stl_order_match_the_input_stl():
    ds = granxr.open_mesh(DATA / "meshGran/post/vtm/liggghts_simulation.pvd")
    assert ds.timestep.values.tolist() == [0, 10000]
    assert set(ds.mesh.values) == {"cad", "inface"} and ds.sizes["cell"] == 94
    cad = granxr.open_mesh(DATA / "meshGran/post/vtm/meshGran_0.vtm", block="cad")
    assert cad.sizes["cell"] == 92
    # the deck scales mesh.stl by 0.001 and rotates it: areas per triangle survive that
    stl = granxr.open_mesh(DATA / "meshGran/meshes/mesh.stl")
    np.testing.assert_allclose(stl.area.values * 1e-6, cad.area.values, rtol=1e-4)
    np.testing.assert_allclose(cad.area.values, cad.liggghts_area.values[0], rtol=1e-5)
    with pytest.raises(VTKFormatError, match="no a block named 'nope'"):
        granxr.open_mesh(DATA / "meshGran/post/vtm/meshGran_0.vtm", block="nope")


def test_mesh_stl_output_equals_vtk_output_and_input_times_scale():
    vtk = granxr.open_mesh(DATA / "insert_stream/post/face_*.vtk")
    out = granxr.open_mesh(DATA / "insert_stream/post/face_*.stl")
    inp = granxr.open_mesh(DATA / "insert_stream/face.stl")  # `scale 0.005` in the deck
    assert out.attrs["format"] == "stl" and inp.timestep.values.tolist() == [0]
    np.testing.assert_allclose(out.points.values, vtk.points.values, atol=2e-6)
    np.testing.assert_allclose(out.points.values, inp.points.values * 0.005, atol=2e-6)


def test_moving_mesh_keeps_points_per_frame(tmp_path):
    tri = np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0]]], float)
    for k in range(3):
        write_vtk(
            tmp_path / f"mv_{k * 100}.vtp",
            _mesh(tri + [0, 0, 0.5 * k], v=np.array([[0, 0, 0.5]])),
            format="xml",
            binary=True,
            compressor="zlib",
        )
    ds = granxr.open_mesh(str(tmp_path / "mv_*.vtp"))
    assert ds.attrs["mesh_motion"] == "moving"
    assert ds.points.dims == ("frame", "cell", "vertex", "spatial")
    assert ds.points.values[:, 0, 0, 2].tolist() == [0.0, 0.5, 1.0]
    assert ds.v.dims == ("frame", "cell", "spatial")
    assert ds.area.dims == ("frame", "cell")


def test_wall_force_without_stress_components_uses_normal_part():
    tri = np.array([[[0, 0, 0], [2, 0, 0], [0, 2, 0]]], float)  # area 2, normal +z
    ds = granxr.io.mesh._assemble(
        [
            granxr.io.mesh._MeshFrame(
                "mem", 0, tri, cell_data={"normal_stress_average": np.array([3.0])}
            )
        ]
    )
    force = wall_force(ds)
    assert force.values.tolist() == [[0.0, 0.0, 6.0]]
    assert "normal part only" in force.attrs["comment"]
    assert mean_pressure(ds).values.tolist() == [3.0]
    with pytest.raises(KeyError):
        wall_force(ds.drop_vars("normal_stress_average"))


def test_stl_ascii_binary_and_bad(tmp_path):
    ascii_mesh = read_stl(DATA / "chute_wear/insertion_face.stl")
    assert ascii_mesh.triangles.shape == (2, 3, 3)
    assert ascii_mesh.solids == [("INSERTION_FACE", 0, 2)]
    rec = np.zeros(2, [("normal", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
    rec["v"] = ascii_mesh.triangles
    rec["normal"] = ascii_mesh.normals
    blob = b"binary".ljust(80, b"\0") + np.uint32(2).tobytes() + rec.tobytes()
    (tmp_path / "b.stl").write_bytes(blob)
    binary = read_stl(tmp_path / "b.stl")
    np.testing.assert_allclose(binary.triangles, ascii_mesh.triangles, rtol=1e-7)
    (tmp_path / "short.stl").write_bytes(blob[:-10])
    with pytest.raises(STLFormatError, match="truncated") as err:
        read_stl(tmp_path / "short.stl")
    assert "short.stl" in str(err.value)
    text = (DATA / "chute_wear/insertion_face.stl").read_text()
    (tmp_path / "cut.stl").write_text(text[: len(text) // 2])
    with pytest.raises(STLFormatError):
        read_stl(tmp_path / "cut.stl")


def test_bad_mesh_series(tmp_path):
    tri = np.zeros((1, 3, 3))
    write_vtk(tmp_path / "a_1.vtk", _mesh(tri))
    write_vtk(tmp_path / "a_2.vtk", _mesh(np.zeros((2, 3, 3))))
    with pytest.raises(VTKFormatError, match="2 triangles") as err:
        granxr.open_mesh(str(tmp_path / "a_*.vtk"))
    assert "a_2.vtk" in str(err.value)
    quad = VTKData(
        kind="polydata",
        path="",
        points=np.zeros((4, 3), np.float32),
        connectivity=np.arange(4),
        offsets=np.array([0, 4]),
        cell_types=np.array([9], np.uint8),
    )
    write_vtk(tmp_path / "q.vtk", quad)
    with pytest.raises(VTKFormatError, match="triangles"):
        granxr.open_mesh(tmp_path / "q.vtk")


def test_units_follow_the_dataset_unit_system():
    si = granxr.open_mesh(DATA / "chute_wear/post/meshall_100000.vtk")
    cgs = granxr.open_mesh(DATA / "chute_wear/post/meshall_100000.vtk", units="cgs")
    assert cgs.attrs["units_system"] == "cgs"
    np.testing.assert_allclose(cgs.area.values, si.area.values * 1e4)
    force = cgs.gran.wall_force()
    np.testing.assert_allclose(force.values, si.gran.wall_force().values * 1e5)  # N -> dyn
    assert force.attrs["units"] != "N"
    np.testing.assert_allclose(
        cgs.gran.mean_pressure().values, si.gran.mean_pressure().values * 10.0
    )  # Pa -> dyn cm-2


def test_mpi_run_triangles_back_in_stl_order_and_force_matches_thermo():
    # meshGran for 4000 steps under `mpirun -np 2`: triangles are written by owner rank
    folder = DATA / "meshGran_mpi2"
    raw = read_vtk(folder / "post/wall_4000.vtk").cell_data["meshid"]
    assert not (np.diff(raw) > 0).all()  # as written: not in STL order
    legacy = granxr.open_mesh(str(folder / "post/wall_*.vtk"))
    pvtp = granxr.open_mesh(str(folder / "post/pwall_*.pvtp"))  # one piece per rank
    for ds in (legacy, pvtp):
        assert ds.timestep.values.tolist() == [0, 2000, 4000]
        assert ds.meshid.values.tolist() == [list(range(92))] * 3
    np.testing.assert_allclose(legacy.points.values, pvtp.points.values, atol=5e-6)
    # the input STL (scaled by 0.001 in the deck) has the same triangle areas, in the same order
    stl = granxr.open_mesh(DATA / "meshGran/meshes/mesh.stl")
    np.testing.assert_allclose(legacy.area.values, stl.area.values * 1e-6, rtol=1e-4)
    log = (folder / "log.liggghts").read_text().splitlines()
    row = next(line.split() for line in log if line.split()[:1] == ["4000"])
    for ds in (legacy, pvtp):
        np.testing.assert_allclose(
            ds.gran.wall_force().values[2], [float(v) for v in row[3:6]], rtol=1e-6
        )


def test_wall_velocity_written_only_once_the_mesh_moves_is_kept():
    # real LIGGGHTS: `dump mesh/vtk ... id vel stress`; the wall stands still for 200 steps,
    # then `fix move/mesh ... linear 0 0 0.5`: only frames 300 and 400 have the `v` array
    folder = DATA / "moving_mesh"
    raw = [read_vtk(p).cell_data for p in sorted((folder / "post").glob("plate_*.vtk"))]
    assert ["v" in cd for cd in raw] == [False, False, False, True, True]
    ds = granxr.open_mesh(str(folder / "post/plate_*.vtk"))
    assert ds.timestep.values.tolist() == [0, 100, 200, 300, 400]
    assert ds.v.dims == ("frame", "cell", "spatial")
    assert bool(ds.v.isel(frame=slice(0, 3)).isnull().all())
    np.testing.assert_array_equal(ds.v.values[3:], [[[0, 0, 0.5]] * 2] * 2)
    assert ds.v.attrs["absent_frames"].tolist() == [0, 1, 2]
    assert ds.v.attrs["units"] == "m s-1" and "absent_frames" in ds.v.attrs["comment"]
    # arrays of every frame are unchanged and carry no absence note
    assert ds.meshid.dtype == np.int32 and ds.meshid.values.tolist() == [[0, 1]] * 5
    assert "absent_frames" not in ds.meshid.attrs
    assert "absent_frames" not in ds.normal_stress_average.attrs
    # the wall velocity is the one the points move with (dt = 1e-5 in the deck)
    z = ds.points.values[:, 0, 0, 2]
    assert (z[3] - z[2]) / (100 * 1e-5) == pytest.approx(0.5, rel=1e-4)
    assert (z[4] - z[3]) / (100 * 1e-5) == pytest.approx(0.5, rel=1e-4)
    cgs = granxr.open_mesh(str(folder / "post/plate_*.vtk"), units="cgs")
    assert cgs.v.attrs["absent_frames"].tolist() == [0, 1, 2]
    np.testing.assert_allclose(cgs.v.values[3:], 100 * ds.v.values[3:])


def test_integer_array_absent_in_some_frames_keeps_its_dtype(tmp_path):
    tri = np.zeros((2, 3, 3))
    tri[:, 1, 0] = tri[:, 2, 1] = 1
    write_vtk(tmp_path / "w_1.vtk", _mesh(tri, wear=np.array([1.0, 2.0])))
    write_vtk(
        tmp_path / "w_2.vtk",
        _mesh(tri, wear=np.array([3.0, 4.0]), owner=np.array([0, 1], np.int32)),
    )
    ds = granxr.open_mesh(str(tmp_path / "w_*.vtk"))
    assert ds.wear.values.tolist() == [[1.0, 2.0], [3.0, 4.0]]
    assert ds.owner.dtype == np.int32
    assert ds.owner.values.tolist() == [[INT_FILL, INT_FILL], [0, 1]]
    assert ds.owner.encoding["_FillValue"] == INT_FILL
    assert ds.owner.attrs["absent_frames"].tolist() == [0]
    assert str(INT_FILL) in ds.owner.attrs["comment"]
    ds.to_netcdf(tmp_path / "m.nc")
    with xr.open_dataset(tmp_path / "m.nc", engine=xr.backends.NetCDF4BackendEntrypoint) as back:
        back = back.load()
    assert back.owner.isel(frame=0).isnull().all() and back.owner.values[1].tolist() == [0, 1]
    assert np.atleast_1d(back.owner.attrs["absent_frames"]).tolist() == [0]  # NetCDF: scalar


def test_array_of_one_block_only_is_kept_for_its_cells():
    # a moving mesh beside a static one in one multiblock frame: only the first has `v`
    tri = np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0]]], float)
    moving = _mesh(tri, v=np.array([[0.0, 0.0, 0.5]]), meshid=np.array([0], np.int32))
    still = _mesh(tri + 2, meshid=np.array([0], np.int32))
    data = VTKData(
        kind="multiblock",
        path="",
        blocks=[
            VTKBlock(name="lid", index=0, data=moving),
            VTKBlock(name="floor", index=1, data=still),
        ],
    )
    ds = _assemble([_from_vtk("mem", data, 0, None)])
    assert ds.mesh.values.tolist() == ["lid", "floor"]
    assert ds.v.values[0, 0].tolist() == [0.0, 0.0, 0.5]
    assert bool(ds.v.isel(cell=1).isnull().all())
    assert ds.meshid.values.tolist() == [[0, 0]]


def test_array_with_different_component_counts_is_refused(tmp_path):
    tri = np.zeros((1, 3, 3))
    tri[0, 1, 0] = tri[0, 2, 1] = 1
    write_vtk(tmp_path / "c_1.vtk", _mesh(tri, stress=np.array([1.0])))
    write_vtk(tmp_path / "c_2.vtk", _mesh(tri, stress=np.array([[1.0, 2.0, 3.0]])))
    with pytest.raises(VTKFormatError, match="'stress' has different component counts"):
        granxr.open_mesh(str(tmp_path / "c_*.vtk"))
