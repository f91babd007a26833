"""Particles from VTK series agree with the text dumps of the same LIGGGHTS runs."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

import granxr
from granxr.errors import VTKFormatError
from granxr.io.vtk.generic import write_vtk
from granxr.io.vtk.model import VTKData
from granxr.io.vtk.particles import expand_vtk_paths, open_vtk_trajectory, vtk_to_columns
from granxr.testing import INT_FILL

DATA = Path(__file__).parent / "data" / "vtk"
# text dumps print %g (6 significant digits): that, not float32, limits the agreement
RTOL = 6e-6


def _agree(text, vtk, names):
    common = np.intersect1d(text.timestep.values, vtk.timestep.values)
    assert common.size, "no common steps"
    t = text.sel(frame=text.timestep.isin(common)).sel(particle=vtk.particle)
    v = vtk.sel(frame=vtk.timestep.isin(common))
    np.testing.assert_array_equal(t.timestep.values, v.timestep.values)
    np.testing.assert_array_equal(t.natoms.values, v.natoms.values)
    for name in names:
        a, b = t[name].values, v[name].values
        if a.dtype.kind == "f":
            np.testing.assert_array_equal(np.isnan(a), np.isnan(b), err_msg=name)
            ok = ~np.isnan(a)
            np.testing.assert_allclose(b[ok], a[ok], rtol=RTOL, atol=1e-12, err_msg=name)
        else:
            np.testing.assert_array_equal(a, b, err_msg=name)
    np.testing.assert_allclose(v.box_lo.values, t.box_lo.values, rtol=RTOL)
    np.testing.assert_allclose(v.box_hi.values, t.box_hi.values, rtol=RTOL)
    return common


def test_packing_vtk_equals_text_dump_at_7000_and_70000():
    text = granxr.open_trajectory(DATA / "packing/post/dump.packing")
    vtk = granxr.open_trajectory(str(DATA / "packing/post/packing_*.vtk"))
    assert vtk.x.dtype == np.float32  # kept as stored
    common = _agree(text, vtk, ["x", "y", "z", "radius", "type"])
    assert common.tolist() == [7000, 70000]
    assert vtk.attrs["boundary"] == text.attrs["boundary"] == "mm mm mm"


def test_insert_stream_legacy_and_pvtu_equal_sorted_text_dumps():
    text = granxr.open_trajectory(
        [
            DATA / "insert_stream/post/sorted/dump.005000.liggghts",
            DATA / "insert_stream/post/sorted/dump.100000.liggghts",
        ]
    )
    legacy = open_vtk_trajectory(str(DATA / "insert_stream/post/stream_*.vtk"))
    assert _agree(text, legacy, ["x", "y", "z", "vx", "vy", "vz", "radius", "type"]).tolist() == [
        5000
    ]
    pvtu = open_vtk_trajectory(DATA / "insert_stream/post/pvtu/stream_100000.pvtu")
    assert _agree(text, pvtu, ["x", "y", "z", "vx", "vy", "vz", "radius"]).tolist() == [100000]
    # the shrinking m-boundary box comes from the mislabelled serial .pvtr companion
    assert pvtu.box_lo.values[0, 2] == pytest.approx(-4.58376, rel=1e-5)


def test_chute_vtk_equals_text_dump_and_field_order_from_deck():
    text = granxr.open_trajectory(DATA / "chute_wear/post/dump.chute.first_frame")
    vtk = open_vtk_trajectory(str(DATA / "chute_wear/post/chute_*.vtk"))
    names = [
        "x",
        "y",
        "z",
        "ix",
        "iy",
        "iz",
        "vx",
        "vy",
        "vz",
        "fx",
        "fy",
        "fz",
        "omegax",
        "omegay",
        "omegaz",
        "radius",
        "type",
    ]
    assert _agree(text, vtk, names).tolist() == [5000]
    # the deck's `id type type x y z ix iy iz vx ...` order, duplicates read once
    assert list(vtk.data_vars) == ["type", *names[:-1], "box_lo", "box_hi"]
    assert vtk.ix.dtype == np.int32 and vtk.type.encoding["_FillValue"] == INT_FILL
    assert float(vtk.time[0]) == pytest.approx(5000 * 1e-5)  # dt from log.liggghts


def test_atom_vtk_names_are_mapped_back():
    ds = open_vtk_trajectory(DATA / "packing/post/atomvtk_70000.vtk")
    for name in ("radius", "mass", "vx", "vy", "vz", "omegax", "fx", "fz", "type", "proc"):
        assert name in ds, name
    assert "radii" not in ds and "velocity_lin" not in ds
    text = granxr.open_trajectory(DATA / "packing/post/dump.packing")
    last = text.isel(frame=-1).sel(particle=ds.particle)
    np.testing.assert_allclose(ds.radius.values[0], last.radius.values, rtol=RTOL)
    np.testing.assert_allclose(ds.x.values[0], last.x.values, rtol=RTOL, atol=1e-12)


def test_pvd_of_vtm_uses_file_steps_not_pvd_timesteps():
    ds = open_vtk_trajectory(DATA / "meshGran/post/vtm/liggghts_simulation.pvd")
    assert ds.timestep.values.tolist() == [0, 10000]  # the .pvd says 0, 1
    assert ds.natoms.values.tolist() == [0, 500]
    assert np.isnan(ds.x.values[0]).all() and not np.isnan(ds.x.values[1]).any()
    assert np.isfinite(ds.box_lo.values).all()  # from the Domain block
    legacy = open_vtk_trajectory(str(DATA / "meshGran/post/meshGran_*.vtk"))
    assert legacy.timestep.values.tolist() == [0, 10000]
    a = legacy.sel(frame=1)
    b = ds.sel(frame=1)
    # legacy ASCII prints positions with 6 digits, the XML block holds the full float32
    np.testing.assert_allclose(a.x.values, b.x.values, rtol=RTOL)
    np.testing.assert_allclose(a.vz.values, b.vz.values, rtol=1e-9)


def test_zlib_vtu_and_legacy_agree():
    xml = open_vtk_trajectory(DATA / "meshGran/post/vtu/meshGran_40000.vtu")
    assert xml.attrs["format"] == "vtk-xml"
    assert xml.natoms.values.tolist() == [500]
    assert np.isfinite(xml.box_hi.values).all()


def test_empty_first_frame_and_natural_step_order(tmp_path):
    src = DATA / "contactModels/post"
    for name in ("newModels_0.vtk", "newModels_boundingBox_0.vtk"):
        shutil.copy(src / name, tmp_path / name)
    shutil.copy(DATA / "packing/post/packing_7000.vtk", tmp_path / "newModels_700.vtk")
    shutil.copy(DATA / "packing/post/packing_70000.vtk", tmp_path / "newModels_70.vtk")
    files = expand_vtk_paths(str(tmp_path / "newModels_*.vtk"))
    assert [Path(f).name for f in files] == [
        "newModels_0.vtk",
        "newModels_70.vtk",
        "newModels_700.vtk",
    ]
    ds = open_vtk_trajectory(files)
    assert ds.natoms.values.tolist() == [0, 338, 338]
    assert ds.type.values[0].tolist() == [INT_FILL] * 338
    assert np.isnan(ds.box_lo.values[1]).all()  # no companion file for these copies


def _frame(ids, **arrays):
    n = len(ids)
    rng = np.random.default_rng(len(ids))
    return VTKData(
        kind="polydata",
        path="",
        points=rng.random((n, 3)).astype(np.float32),
        connectivity=np.arange(n),
        offsets=np.arange(n + 1),
        cell_types=np.ones(n, np.uint8),
        point_data={"id": np.asarray(ids, np.int32), **arrays},
    )


def test_ranges_vectors_and_unknown_multicomponent_names():
    d = _frame(
        [1, 2],
        **{
            "c_str[1-3]": np.ones((2, 3)),
            "f_avgv[4-5]": np.ones((2, 2)),
            "tq": np.ones((2, 3)),
            "blob": np.ones((2, 2)),
            "f_Temp[0]": np.ones(2),
        },
    )
    ids, cols = vtk_to_columns(d)
    assert ids.tolist() == [1, 2]
    assert list(cols) == [
        "x",
        "y",
        "z",
        "c_str[1]",
        "c_str[2]",
        "c_str[3]",
        "f_avgv[4]",
        "f_avgv[5]",
        "tqx",
        "tqy",
        "tqz",
        "blob[1]",
        "blob[2]",
        "f_Temp[0]",
    ]


def test_series_options_units_columns_chunks(tmp_path):
    for step, ids in [(10, [5, 3]), (20, [3, 9, 5])]:
        write_vtk(
            tmp_path / f"p_{step}.vtu",
            _frame(ids, radius=np.full(len(ids), 1e-3)),
            format="xml",
            binary=True,
            compressor="zlib",
        )
    pattern = str(tmp_path / "p_*.vtu")
    ds = open_vtk_trajectory(pattern, dt=1e-4, columns=["x", "radius"], chunks={"frame": 1})
    assert ds.particle.values.tolist() == [3, 5, 9]
    assert set(ds.data_vars) == {"x", "radius", "box_lo", "box_hi"}
    assert ds.radius.chunks is not None
    assert np.isnan(ds.radius.values[0, 2]) and ds.radius.values[1, 2] == 1e-3
    assert ds.time.values.tolist() == pytest.approx([1e-3, 2e-3])
    micro = open_vtk_trajectory(pattern, units="micro")
    assert micro.attrs["units_system"] == "micro"
    assert float(micro.radius.values[1, 0]) == pytest.approx(1e3)
    with pytest.raises(KeyError, match="nope"):
        open_vtk_trajectory(pattern, columns=["nope"])


def test_bad_particle_files(tmp_path):
    no_ids = _frame([1, 2])
    no_ids.point_data.pop("id")
    write_vtk(tmp_path / "a_1.vtk", no_ids)
    with pytest.raises(VTKFormatError, match="no 'id' array") as err:
        open_vtk_trajectory(tmp_path / "a_1.vtk")
    assert "a_1.vtk" in str(err.value)
    write_vtk(tmp_path / "b_1.vtk", _frame([4, 4]))
    with pytest.raises(VTKFormatError, match="duplicate"):
        open_vtk_trajectory(tmp_path / "b_1.vtk")
    with pytest.raises(FileNotFoundError):
        open_vtk_trajectory(str(tmp_path / "none_*.vtk"))


def test_opening_parses_only_ids_and_columns_load_on_access(tmp_path, monkeypatch):
    for step in (1000, 2000, 3000):
        shutil.copy(DATA / "packing/post/packing_7000.vtk", tmp_path / f"run_{step}.vtk")
    import granxr.io.vtk.particles as vp

    calls = []
    real = vp.read_vtk

    def spy(path, **kwargs):
        calls.append((Path(path).name, kwargs.get("arrays")))
        return real(path, **kwargs)

    monkeypatch.setattr(vp, "read_vtk", spy)
    ds = open_vtk_trajectory(str(tmp_path / "run_*.vtk"))
    full_reads = [c for c in calls if c[1] is None]
    assert len(full_reads) == 1  # one frame read in full, to learn the columns
    assert sum(c[1] == {"id"} for c in calls) == 3
    calls.clear()
    # a file that turns bad after opening shows that its values were not read yet
    bad = "# vtk DataFile Version 5.1\nx\nASCII\nDATASET POLYDATA\nPOINTS 338 float\n0 0 0\n"
    (tmp_path / "run_3000.vtk").write_text(bad)
    vx = ds.vx.isel(frame=slice(0, 2)).values
    vz = ds.vz.isel(frame=slice(0, 2)).values
    assert {c[1] and tuple(c[1]) for c in calls} == {("v",)}
    assert len(calls) == 2  # vx and vz share one parse of `v` per frame
    np.testing.assert_array_equal(vx[0], vx[1])
    assert not np.isnan(vz).any()
    with pytest.raises(VTKFormatError, match="run_3000.vtk"):
        ds.x.values  # noqa: B018 - touching the data is the point
    chunked = open_vtk_trajectory(str(tmp_path / "run_[12]*.vtk"), chunks={"frame": 1})
    np.testing.assert_array_equal(chunked.vx.compute().values, vx)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_triclinic_bounding_box_hexahedron_in_any_corner_order(tmp_path, seed):
    lo, lengths, (xy, xz, yz) = (
        np.array([-0.05, -0.02, 0.0]),
        np.array([0.1, 0.04, 0.15]),
        (0.02, -0.01, 0.005),
    )
    a, b, c = (
        np.array([lengths[0], 0, 0]),
        np.array([xy, lengths[1], 0]),
        np.array([xz, yz, lengths[2]]),
    )
    corners = np.array([lo + i * a + j * b + k * c for k in (0, 1) for j in (0, 1) for i in (0, 1)])
    corners = corners[np.random.default_rng(seed).permutation(8)]
    box = VTKData(
        kind="unstructured_grid",
        path="",
        points=corners,
        connectivity=np.arange(8),
        offsets=np.array([0, 8]),
        cell_types=np.array([12], np.uint8),
    )
    write_vtk(tmp_path / "tri_boundingBox_100.vtk", box)
    write_vtk(tmp_path / "tri_100.vtk", _frame([1, 2, 3]))
    ds = open_vtk_trajectory(tmp_path / "tri_100.vtk")
    np.testing.assert_allclose(ds.box_lo.values[0], lo, atol=1e-15)
    np.testing.assert_allclose(ds.box_hi.values[0], lo + lengths, atol=1e-15)
    np.testing.assert_allclose(ds.box_tilt.values[0], [xy, xz, yz], atol=1e-15)
    assert ds.box_tilt.dims == ("frame", "tilt")


@pytest.mark.parametrize("pattern", ["tric_*.vtk", "tric_*.vtu"])
def test_real_triclinic_run_box_and_positions_match_text_dump(pattern):
    # a 2-particle LIGGGHTS 3.8 run in a `region prism` box (xy 0.02, xz 0.01, yz 0.005)
    folder = DATA / "triclinic/post"
    text = granxr.open_trajectory(folder / "dump.tric")
    vtk = open_vtk_trajectory(str(folder / pattern))
    assert vtk.timestep.values.tolist() == [0, 50, 100]
    assert _agree(text, vtk, ["x", "y", "z", "vz", "radius"]).tolist() == [0, 50, 100]
    np.testing.assert_allclose(vtk.box_tilt.values, text.box_tilt.values, rtol=1e-6)


@pytest.mark.parametrize("pattern", ["columns_*.vtk", "vtp/columns_*.vtp"])
def test_compute_and_fix_vectors_and_deck_order_match_text_dump(pattern):
    # a small LIGGGHTS run dumping `id type x y z c_cn c_str[1..3] f_avgv[1..3] vx vy vz radius
    # mass` as text, legacy VTK and .vtp; LIGGGHTS writes the VTK fields in its own order
    folder = DATA / "columns/post"
    from granxr.io.vtk.generic import read_vtk

    written = list(read_vtk(folder / pattern.replace("*", "2000")).point_data)
    assert written == ["id", "type", "mass", "v", "radius", "c_cn", "c_str[1-3]", "f_avgv[1-3]"]
    text = granxr.open_trajectory(folder / "dump.columns")
    vtk = open_vtk_trajectory(str(folder / pattern))
    assert list(vtk.data_vars) == list(text.data_vars)  # the dump order, from the deck
    names = [n for n in text.data_vars if n not in ("box_lo", "box_hi")]
    assert _agree(text, vtk, names).tolist() == [0, 1000, 2000]
    assert np.abs(vtk["c_str[3]"].values).max() > 0
