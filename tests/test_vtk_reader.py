"""granxr.io.vtk.model.read_vtk: real LIGGGHTS files, round trips, bad input."""

from __future__ import annotations

import base64
import zlib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from granxr.errors import VTKFormatError
from granxr.io.vtk.generic import read_vtk, write_vtk
from granxr.io.vtk.model import VTKData, sniff_vtk

DATA = Path(__file__).parent / "data" / "vtk"

# (file, kind, n_points, n_cells, {array: shape}) as listed in the corpus MANIFESTs
REAL_FILES = [
    (
        "packing/post/packing_7000.vtk",
        "polydata",
        338,
        338,
        {
            "id": (338,),
            "type": (338,),
            "i": (338, 3),
            "v": (338, 3),
            "f": (338, 3),
            "radius": (338,),
            "omega": (338, 3),
        },
    ),
    (
        "packing/post/atomvtk_70000.vtk",
        "unstructured_grid",
        338,
        338,
        {
            "radii": (338,),
            "id": (338,),
            "type": (338,),
            "proc": (338,),
            "mass": (338,),
            "velocity_lin": (338, 3),
            "velocity_ang": (338, 3),
            "force": (338, 3),
        },
    ),
    ("packing/post/packing_boundingBox_7000.vtk", "rectilinear_grid", 8, 0, {}),
    ("insert_stream/post/decomp_100000.vtk", "rectilinear_grid", 8, 0, {}),
    ("insert_stream/post/face_100000.vtk", "polydata", 258, 86, {"owner": (86,), "area": (86,)}),
    (
        "insert_stream/post/pvtu/stream_100000.pvtu",
        "unstructured_grid",
        1200,
        1200,
        {"id": (1200,), "type": (1200,), "v": (1200, 3), "radius": (1200,)},
    ),
    ("insert_stream/post/pvtu/stream_boundingBox_100000.pvtr", "rectilinear_grid", 8, 0, {}),
    (
        "chute_wear/post/meshall_100000.vtk",
        "polydata",
        4848,
        1616,
        {
            "normal_stress_average": (1616,),
            "shear_stress_average": (1616,),
            "stress": (1616, 3),
            "meshid": (1616,),
            "wear": (1616,),
            "owner": (1616,),
            "area": (1616,),
            "active_edges": (1616,),
            "active_corners": (1616,),
            "nneighs": (1616,),
        },
    ),
    (
        "chute_wear/post/meshinterp_100000.vtk",
        "polydata",
        4848,
        1616,
        {"normal_stress_average": (4848,), "shear_stress_average": (4848,), "wear": (4848,)},
    ),
    ("contactModels/post/newModels_0.vtk", "polydata", 0, 0, {}),
    (
        "meshGran/post/vtu/meshGran_40000.vtu",
        "unstructured_grid",
        500,
        500,
        {"id": (500,), "type": (500,), "v": (500, 3), "radius": (500,)},
    ),
    ("meshGran/post/vtu/meshGran_boundingBox_40000.vtr", "rectilinear_grid", 8, 0, {}),
    (
        "meshGran/post/vtm/meshGran_10000/meshGran_10000_2.vtp",
        "polydata",
        46,
        23,
        {"id1": (23,), "id2": (23,), "force": (23, 3)},
    ),
    (
        "meshGran/post/vtm/meshGran_10000/meshGran_10000_0.vtp",
        "polydata",
        276,
        92,
        {"meshid": (92,), "area": (92,)},
    ),
]


@pytest.mark.parametrize(
    ("name", "kind", "n_points", "n_cells", "arrays"),
    REAL_FILES,
    ids=[r[0].rsplit("/", 1)[-1] for r in REAL_FILES],
)
def test_real_liggghts_files_match_manifest(name, kind, n_points, n_cells, arrays):
    data = read_vtk(DATA / name)
    assert data.kind == kind
    assert data.n_points == n_points
    assert data.n_cells == n_cells
    got = {k: v.shape for k, v in (data.point_data | data.cell_data).items()}
    assert got == arrays
    assert list(got) == list(arrays)  # file order kept


def test_legacy_51_particles_values_and_dtypes():
    data = read_vtk(DATA / "packing/post/packing_7000.vtk")
    assert data.points.dtype == np.float32
    assert data.point_data["id"].dtype == np.int32
    assert data.version == "5.1"
    # first point and first id as printed in the file
    np.testing.assert_array_equal(data.points[0], np.float32([-0.0268909, -0.0408931, 0.00568726]))
    assert int(data.point_data["id"][0]) == 131
    assert (data.cell_types == 1).all()
    np.testing.assert_array_equal(data.connectivity, np.arange(338))


def test_rectilinear_bbox_coordinates():
    data = read_vtk(DATA / "insert_stream/post/decomp_100000.vtk")
    assert data.version == "2.0"
    x, y, z = data.coordinates
    assert x.tolist() == [-1.0, 1.0] and z.tolist() == pytest.approx([-4.583759, 2.85])
    assert data.points.shape == (8, 3)
    assert data.points[1].tolist() == pytest.approx([1.0, -1.0, -4.583759])  # x varies fastest


def test_xml_inside_vtk_extension_and_sniffing():
    path = DATA / "packing/post/atomvtk_70000.vtk"
    assert sniff_vtk(path) == "xml"
    assert sniff_vtk(DATA / "packing/post/packing_7000.vtk") == "legacy"


def test_zlib_binary_vtu_matches_meshio():
    meshio = pytest.importorskip("meshio")
    path = DATA / "meshGran/post/vtu/meshGran_40000.vtu"
    ours = read_vtk(path)
    try:
        theirs = meshio.read(path)
    except SystemExit:  # meshio exits on what it cannot read
        pytest.fail("meshio could not read a file it is documented to read")
    np.testing.assert_array_equal(ours.points, theirs.points)
    for name in ("id", "type", "v", "radius"):
        np.testing.assert_array_equal(ours.point_data[name], theirs.point_data[name])


def test_multiblock_index_gaps_and_pvd():
    vtm = read_vtk(DATA / "meshGran/post/vtm/meshGran_0.vtm")
    assert [(b.index, b.name) for b in vtm.blocks] == [(0, "cad"), (1, "inface"), (5, "Domain")]
    assert vtm.block("Domain").data.kind == "rectilinear_grid"
    pvd = read_vtk(DATA / "meshGran/post/vtm/liggghts_simulation.pvd")
    assert pvd.kind == "collection"
    assert [b.attrs["timestep"] for b in pvd.blocks] == ["0", "1"]
    assert pvd.blocks[1].data.block("Particles").data.n_points == 500
    lazy = read_vtk(DATA / "meshGran/post/vtm/liggghts_simulation.pvd", blocks=False)
    assert all(b.data is None and Path(b.path).exists() for b in lazy.blocks)


# -- round trips through the writer ------------------------------------------------------------


def _sample(kind: str = "polydata", seed: int = 0) -> VTKData:
    rng = np.random.default_rng(seed)
    if kind == "unstructured_grid":
        n = 7
        return VTKData(
            kind=kind,
            path="",
            points=rng.random((n, 3)).astype(np.float32),
            connectivity=np.arange(n),
            offsets=np.arange(n + 1),
            cell_types=np.ones(n, np.uint8),
            point_data={
                "id": rng.permutation(n).astype(np.int32) + 1,
                "v": rng.normal(size=(n, 3)),
                "c_str[1-3]": rng.normal(size=(n, 3)),
            },
        )
    # mixed polydata: 2 vertices, 1 line, 2 triangles, 1 quad (exercises every cell set)
    conn = np.array([0, 1, 2, 3, 0, 1, 2, 1, 2, 3, 0, 1, 2, 3])
    offsets = np.array([0, 1, 2, 4, 7, 10, 14])
    types = np.array([1, 1, 3, 5, 5, 9], np.uint8)
    return VTKData(
        kind=kind,
        path="",
        points=rng.random((4, 3)).astype(np.float64),
        connectivity=conn,
        offsets=offsets,
        cell_types=types,
        point_data={"interp": rng.random(4)},
        cell_data={
            "wear": rng.random(6),
            "meshid": np.arange(6, dtype=np.int32),
            "stress": rng.normal(size=(6, 3)),
        },
    )


WRITE_OPTIONS = [
    dict(format="legacy"),
    dict(format="legacy", binary=True),
    dict(format="legacy", version="4.2"),
    dict(format="legacy", version="4.2", binary=True),
    dict(format="xml"),
    dict(format="xml", binary=True),
    dict(format="xml", binary=True, compressor="zlib"),
    dict(format="xml", binary=True, compressor="zlib", header_type="UInt64"),
    dict(format="xml", binary=True, appended=True),
    dict(format="xml", binary=True, appended=True, compressor="zlib", header_type="UInt64"),
]


@pytest.mark.parametrize("options", WRITE_OPTIONS, ids=lambda o: "-".join(map(str, o.values())))
@pytest.mark.parametrize("kind", ["polydata", "unstructured_grid"])
def test_round_trip(tmp_path, kind, options):
    data = _sample(kind)
    path = tmp_path / "f.vtk"  # extension says nothing: content decides
    write_vtk(path, data, **options)
    back = read_vtk(path)
    assert back.kind == kind
    np.testing.assert_array_equal(back.points, data.points)
    np.testing.assert_array_equal(back.connectivity, data.connectivity)
    np.testing.assert_array_equal(back.offsets, data.offsets)
    np.testing.assert_array_equal(back.cell_types, data.cell_types)
    for attr in ("point_data", "cell_data"):
        ours, theirs = getattr(data, attr), getattr(back, attr)
        assert list(ours) == list(theirs)
        for name in ours:
            np.testing.assert_array_equal(theirs[name], ours[name])


def test_legacy_classic_mixed_cell_sizes_and_metadata(tmp_path):
    text = """# vtk DataFile Version 4.2
mixed
ASCII
DATASET UNSTRUCTURED_GRID
POINTS 4 double
0 0 0 1 0 0 0 1 0 nan 0 1
CELLS 2 7
3 0 1 2
2 2 3
CELL_TYPES 2
5
3
CELL_DATA 2
SCALARS pressure float 1
LOOKUP_TABLE default
1.5 -2
METADATA
INFORMATION 0

POINT_DATA 4
VECTORS vel double
1 2 3 4 5 6 7 8 9 10 11 12
"""
    path = tmp_path / "mixed.vtk"
    path.write_text(text)
    data = read_vtk(path)
    assert data.offsets.tolist() == [0, 3, 5]
    assert data.connectivity.tolist() == [0, 1, 2, 2, 3]
    assert data.cell_types.tolist() == [5, 3]
    assert data.cell_data["pressure"].tolist() == [1.5, -2.0]
    assert data.point_data["vel"].shape == (4, 3)
    assert np.isnan(data.points[3, 0])


def test_pvtu_missing_and_absent_pieces(tmp_path):
    piece = _sample("unstructured_grid")
    write_vtk(tmp_path / "p_0.vtu", piece, format="xml", binary=True, compressor="zlib")
    header = (
        '<VTKFile type="PUnstructuredGrid" version="0.1"><PUnstructuredGrid>'
        '<PPointData><PDataArray type="Int32" Name="id"/>'
        '<PDataArray type="Float64" Name="v" NumberOfComponents="3"/></PPointData>'
        '<PPoints><PDataArray type="Float32" NumberOfComponents="3"/></PPoints>{}'
        "</PUnstructuredGrid></VTKFile>"
    )
    (tmp_path / "two.pvtu").write_text(
        header.format('<Piece Source="p_0.vtu"/><Piece Source="p_0.vtu"/>')
    )
    two = read_vtk(tmp_path / "two.pvtu")
    assert two.n_points == 14 and two.connectivity[7] == 7  # second piece renumbered
    (tmp_path / "gone.pvtu").write_text(
        header.format('<Piece Source="p_0.vtu"/><Piece Source="p_1.vtu"/>')
    )
    with pytest.warns(UserWarning, match="p_1.vtu"):
        one = read_vtk(tmp_path / "gone.pvtu")
    assert one.n_points == 7
    (tmp_path / "none.pvtu").write_text(header.format(""))  # every rank was empty
    empty = read_vtk(tmp_path / "none.pvtu")
    assert empty.n_points == 0 and empty.point_data["v"].shape == (0, 3)


# -- bad input ---------------------------------------------------------------------------------


def _write(tmp_path, name, content) -> Path:
    path = tmp_path / name
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    return path


GOOD_LEGACY = (DATA / "packing/post/packing_7000.vtk").read_bytes()


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (GOOD_LEGACY[: len(GOOD_LEGACY) // 2], "expected"),
        (GOOD_LEGACY.replace(b"POINTS 338 float", b"POINTS 339 float"), "expected 1017 values"),
        (GOOD_LEGACY.replace(b"DATASET POLYDATA", b"DATASET STRUCTURED_BLOB"), "unknown"),
        (GOOD_LEGACY.replace(b"radius 1 338 double", b"radius 1 337 double"), "337"),
        (GOOD_LEGACY.replace(b"FIELD FieldData 7", b"FIELD FieldData 8"), "truncated FIELD"),
        (b"hello world\n", "not a VTK file"),
        (
            b"# vtk DataFile Version 5.1\nx\nASCII\nDATASET POLYDATA\nPOINTS 1 float\n0 0 zz\n",
            "non-numeric",
        ),
        (
            b"# vtk DataFile Version 5.1\nx\nASCII\nDATASET POLYDATA\nPOINTS 1 float\n0 0 0\n"
            b"VERTICES 2 1\nOFFSETS vtktypeint64\n0 1\nCONNECTIVITY vtktypeint64\n5\n",
            "outside",
        ),
        (
            b"# vtk DataFile Version 5.1\nx\nBINARY\nDATASET POLYDATA\nPOINTS 10 float\n\x00\x00",
            "truncated binary",
        ),
    ],
)
def test_bad_legacy_input_names_the_file(tmp_path, content, message):
    path = _write(tmp_path, "bad.vtk", content)
    with pytest.raises(VTKFormatError, match=message) as err:
        read_vtk(path)
    assert str(path) in str(err.value)


def _vtu(array_xml: str, compressor: bool = True) -> str:
    comp = ' compressor="vtkZLibDataCompressor"' if compressor else ""
    return (
        f'<VTKFile type="UnstructuredGrid" version="0.1" header_type="UInt32"{comp}>'
        '<UnstructuredGrid><Piece NumberOfPoints="1" NumberOfCells="0"><PointData>'
        f"{array_xml}</PointData><Points>"
        '<DataArray type="Float32" NumberOfComponents="3" format="ascii">0 0 0</DataArray>'
        "</Points></Piece></UnstructuredGrid></VTKFile>"
    )


def _zlib_array(payload: bytes, *, corrupt: bool = False) -> str:
    packed = zlib.compress(payload)
    if corrupt:
        packed = packed[:2] + bytes(b ^ 0xFF for b in packed[2:])
    header = np.array([1, len(payload), len(payload), len(packed)], "<u4").tobytes()
    return (base64.b64encode(header) + base64.b64encode(packed)).decode()


@pytest.mark.parametrize(
    ("body", "message"),
    [
        (
            _vtu(
                '<DataArray type="Float64" Name="r" format="binary">'
                + _zlib_array(np.float64([1.5]).tobytes())
                + "</DataArray>"
            ),
            None,
        ),
        (
            _vtu(
                '<DataArray type="Float64" Name="r" format="binary">'
                + _zlib_array(np.float64([1.5]).tobytes(), corrupt=True)
                + "</DataArray>"
            ),
            "bad compressed",
        ),
        (
            _vtu('<DataArray type="Float64" Name="r" format="binary">AQAA!!!!AAAA</DataArray>'),
            "bad base64",
        ),
        (
            _vtu('<DataArray type="Float64" Name="r" format="ascii">1 2</DataArray>', False),
            "expected 1 tuples",
        ),
        (
            _vtu('<DataArray type="Float64" Name="r" format="ascii">1</DataArray>', False)[:150],
            "malformed XML",
        ),
        ('<VTKFile type="ImageData"><ImageData/></VTKFile>', "unsupported VTK XML type"),
    ],
)
def test_bad_xml_input_names_the_file(tmp_path, body, message):
    path = _write(tmp_path, "bad.vtu", body)
    if message is None:  # the well-formed control case
        assert read_vtk(path).point_data["r"].tolist() == [1.5]
        return
    with pytest.raises(VTKFormatError, match=message) as err:
        read_vtk(path)
    assert str(path) in str(err.value)


def test_missing_file_is_file_not_found(tmp_path):
    with pytest.raises(FileNotFoundError):
        read_vtk(tmp_path / "nope.vtk")


# -- files written by the VTK library itself (VTK 9.7 writers, every encoding) ----------------

VTK_WRITTEN = sorted((DATA / "written_by_vtk").iterdir())


@pytest.mark.parametrize("path", VTK_WRITTEN, ids=lambda p: p.name)
def test_files_written_by_the_vtk_library(path):
    # 50 vertices; points = arange(150) / 7 as float32, id = 1..50, v = arange(150) / 3
    data = read_vtk(path)
    assert data.kind == "polydata" and data.n_points == 50 and data.n_cells == 50
    points = (np.arange(150).reshape(50, 3) / 7).astype(np.float32)
    v = np.arange(150.0).reshape(50, 3) / 3
    np.testing.assert_array_equal(data.point_data["id"], np.arange(1, 51))
    if "ascii" in path.name and path.suffix == ".vtk":  # legacy ASCII prints 6 digits
        np.testing.assert_allclose(data.points, points, rtol=5e-6)
        np.testing.assert_allclose(data.point_data["v"], v, rtol=5e-6)
    else:
        np.testing.assert_array_equal(data.points, points)
        np.testing.assert_array_equal(data.point_data["v"], v)
    assert (data.cell_types == 1).all()


def test_every_copied_vtk_and_stl_file_opens():
    from granxr.io.stl import read_stl

    vtk_like = (".vtk", ".vtu", ".vtp", ".vtr", ".pvtu", ".pvtr", ".vtm", ".pvd")
    files = [p for p in DATA.rglob("*") if p.suffix in vtk_like]
    assert len(files) >= 40
    for path in files:
        data = read_vtk(path)
        assert data.kind in (
            "polydata",
            "unstructured_grid",
            "rectilinear_grid",
            "multiblock",
            "collection",
        ), path
    stls = list(DATA.rglob("*.stl"))
    assert len(stls) >= 5
    for path in stls:
        assert read_stl(path).triangles.shape[0] > 0, path


@pytest.mark.parametrize(
    "path",
    [
        DATA / "packing/post/packing_7000.vtk",
        DATA / "written_by_vtk/legacy51_binary.vtk",
        DATA / "written_by_vtk/legacy42_binary.vtk",
        DATA / "meshGran/post/vtu/meshGran_40000.vtu",
        DATA / "written_by_vtk/xml_appended_zlib_32.vtp",
    ],
    ids=lambda p: p.name,
)
def test_reading_selected_arrays_only(path):
    full = read_vtk(path)
    part = read_vtk(path, arrays={"id"}, geometry=False)
    assert list(part.point_data) == ["id"]
    np.testing.assert_array_equal(part.point_data["id"], full.point_data["id"])
    assert part.n_points == full.n_points and part.n_cells == 0
    assert part.points.dtype == full.points.dtype and np.isnan(part.points).all()
    pts = read_vtk(path, arrays=())
    assert pts.point_data == {} and pts.n_cells == full.n_cells
    np.testing.assert_array_equal(pts.points, full.points)
    only_points = read_vtk(path, arrays=(), geometry="points")
    assert only_points.n_cells == 0
    np.testing.assert_array_equal(only_points.points, full.points)


def test_structure_caches_follow_file_changes(tmp_path):
    import os

    for suffix, options in ((".vtk", {}), (".vtu", {"format": "xml", "binary": True})):
        path = tmp_path / f"c{suffix}"
        a, b = _sample("unstructured_grid", seed=1), _sample("unstructured_grid", seed=2)
        write_vtk(path, a, **options)
        first = read_vtk(path, arrays={"v"}, geometry=False)  # fills the caches
        st = os.stat(path)
        write_vtk(path, b, **options)
        os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000))
        again = read_vtk(path)
        np.testing.assert_array_equal(first.point_data["v"], a.point_data["v"])
        np.testing.assert_array_equal(again.point_data["v"], b.point_data["v"])
        np.testing.assert_array_equal(again.points, b.points)


@settings(max_examples=40, deadline=None)
@given(
    n=st.integers(0, 40),
    seed=st.integers(0, 2**32 - 1),
    options=st.sampled_from(WRITE_OPTIONS),
    kind=st.sampled_from(["polydata", "unstructured_grid"]),
    dtype=st.sampled_from(["i1", "u1", "i2", "u2", "i4", "u4", "i8", "f4", "f8"]),
)
def test_round_trip_property(tmp_path_factory, n, seed, options, kind, dtype):
    rng = np.random.default_rng(seed)
    points = rng.normal(size=(n, 3)).astype(np.float32)
    info = np.iinfo(dtype) if dtype[0] in "iu" else None
    values = (
        rng.integers(info.min, info.max, size=(n, 2), endpoint=True, dtype=dtype)
        if info
        else rng.normal(size=(n, 2)).astype(dtype)
    )
    data = VTKData(
        kind=kind,
        path="",
        points=points,
        connectivity=np.arange(n),
        offsets=np.arange(n + 1),
        cell_types=np.ones(n, np.uint8),
        point_data={"a": values, "b": values[:, 0].copy()},
        cell_data={"c": values[:, 1].copy()},
    )
    path = tmp_path_factory.mktemp("rt") / "f.vtk"
    write_vtk(path, data, **options)
    back = read_vtk(path)
    assert back.n_points == n and back.n_cells == n
    np.testing.assert_array_equal(back.points, points)
    for name, arr in (("a", values), ("b", values[:, 0])):
        assert back.point_data[name].dtype == arr.dtype
        np.testing.assert_array_equal(back.point_data[name], arr)
    np.testing.assert_array_equal(back.cell_data["c"], values[:, 1])
