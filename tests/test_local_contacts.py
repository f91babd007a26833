"""open_contacts on real LIGGGHTS contact output (dump local, local/gran/vtk)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

import granxr
from granxr.errors import LocalFormatError
from granxr.io.local import ALL_KEYWORDS, contact_layout, open_contacts

DATA = Path(__file__).parent / "data"
CONTACTS = DATA / "contacts"


def _raw_rows(path, n_columns):
    """Entry rows of a dump local file, parsed independently of granxr."""
    rows, step = [], None
    lines = path.read_text().splitlines()
    for k, line in enumerate(lines):
        if line.startswith("ITEM: TIMESTEP"):
            step = int(lines[k + 1])
        tokens = line.split()
        if len(tokens) == n_columns and not line.startswith("ITEM"):
            rows.append([step, *map(float, tokens)])
    return np.array(rows)


@pytest.fixture(scope="module")
def pairs():
    return open_contacts(CONTACTS / "pairs.local")


def test_pairs_layout_and_counts(pairs):
    assert pairs.sizes["contact"] == 159 + 750
    assert pairs.step.values.tolist() == [0, 5000, 10000]
    assert pairs.ncontacts.values.tolist() == [0, 159, 750]
    assert pairs.i.dtype == np.int64 and pairs.j.dtype == np.int64
    assert bool((pairs.i < pairs.j).all())
    assert set(np.unique(pairs.frame.values)) == {1, 2}
    assert pairs.attrs["contact_kind"] == "pair"
    for name in ("force", "force_normal", "force_tangential", "torque", "normal"):
        assert pairs[name].dims == ("contact", "spatial")
    assert pairs.history.dims == ("contact", "history_component")


def test_pairs_match_the_raw_rows(pairs):
    raw = _raw_rows(CONTACTS / "pairs.local", 32)
    ids = raw[:, 13:15].astype(int)
    swapped = ids[:, 0] > ids[:, 1]
    assert swapped.any() and (~swapped).any()  # LIGGGHTS writes both orders
    key = {(int(r[0]), *sorted(map(int, r[13:15]))): r for r in raw}
    assert len(key) == len(raw) == pairs.sizes["contact"]  # each pair once
    for c in range(0, pairs.sizes["contact"], 37):
        row = key[(int(pairs.timestep[c]), int(pairs.i[c]), int(pairs.j[c]))]
        sign = -1.0 if row[13] > row[14] else 1.0
        np.testing.assert_allclose(pairs.force.values[c], sign * row[16:19])
        np.testing.assert_allclose(pairs.force_normal.values[c], sign * row[19:22])
        assert pairs.overlap.values[c] == row[32]
        assert pairs.contact_area.values[c] == row[31]
        own = row[1:4] if sign > 0 else row[4:7]
        np.testing.assert_allclose(pairs.position_i.values[c], own)


def test_pair_geometry_is_consistent(pairs):
    # all spheres of contactModels have radius 2.5 mm: overlap = 2 r - distance
    # (positions are written with 6 significant digits: distance to ~1e-7 m)
    np.testing.assert_allclose(pairs.overlap, 0.005 - pairs.distance, atol=2.5e-7)
    np.testing.assert_allclose(np.linalg.norm(pairs.normal, axis=1), 1.0)
    total = pairs.force_normal + pairs.force_tangential
    np.testing.assert_allclose(pairs.force, total, rtol=2e-5, atol=1e-7)
    # the normal force is along the normal, and pushes i away from j in most contacts
    # (damping makes it attractive in a few separating ones)
    along = xr.dot(pairs.force_normal, pairs.normal, dim="spatial")
    np.testing.assert_allclose(np.abs(along), np.linalg.norm(pairs.force_normal, axis=1), rtol=1e-4)
    assert float((along < 0).mean()) > 0.9
    # torque on i = (r_i - overlap / 2) n x F_t
    lever = (0.0025 - pairs.overlap / 2).values[:, None]
    expected = lever * np.cross(pairs.normal.values, pairs.force_tangential.values)
    np.testing.assert_allclose(pairs.torque.values, expected, rtol=2e-3, atol=1e-10)


def test_sorted_within_frames(pairs):
    for _, group in pairs.groupby("frame"):
        key = group.i.values * 10**6 + group.j.values
        assert bool((np.diff(key) > 0).all())


def test_deck_gives_the_same_and_keyword_order_does_not_matter(pairs):
    with_deck = open_contacts(CONTACTS / "pairs.local", deck=CONTACTS / "in.newModels")
    xr.testing.assert_identical(with_deck, pairs)
    shuffled = "delta contactArea history torque force_tangential force_normal force id vel pos"
    xr.testing.assert_identical(open_contacts(CONTACTS / "pairs.local", keywords=shuffled), pairs)


def test_subset_of_columns_from_deck():
    ds = open_contacts(CONTACTS / "pairs_ids.50000", deck=CONTACTS / "in.newModels")
    assert ds.sizes["contact"] == 4812
    assert {"i", "j", "periodic", "index"} <= set(ds.data_vars)
    assert "force" not in ds and "normal" not in ds
    assert ds.index.dtype == np.int64
    assert bool((ds.i < ds.j).all()) and int(ds.periodic.sum()) == 0
    raw = _raw_rows(CONTACTS / "pairs_ids.50000", 4)
    assert sorted(map(tuple, np.sort(raw[:, 2:4].astype(int), axis=1))) == sorted(
        zip(ds.i.values.tolist(), ds.j.values.tolist(), strict=True)
    )


def test_vtk_contacts_match_the_text_dump(pairs):
    vtk = open_contacts(CONTACTS / "pairs_10000.vtk")
    text = pairs.isel(contact=pairs.timestep.values == 10000)
    assert vtk.sizes["contact"] == 750 and vtk.step.values.tolist() == [10000]
    np.testing.assert_array_equal(vtk.i, text.i)
    np.testing.assert_array_equal(vtk.j, text.j)
    for name in ("force", "force_normal", "force_tangential", "overlap", "contact_area"):
        np.testing.assert_allclose(vtk[name], text[name], rtol=1e-5, err_msg=name)
    # VTK stores the centres as float32
    np.testing.assert_allclose(vtk.position_i, text.position_i, atol=2e-7)
    assert "history" not in vtk and "periodic" not in vtk  # not written by local/gran/vtk


def test_custom_vtm_contact_blocks():
    # dump custom/vtm ... local_gran pgl local_gran wgl (compute ... pos id force)
    pairs = open_contacts(CONTACTS / "meshGran_10000.vtm")
    assert pairs.step.values.tolist() == [10000] and pairs.sizes["contact"] == 23
    assert pairs.i.dtype == np.int64 and bool((pairs.i < pairs.j).all())
    assert {"force", "normal", "distance"} <= set(pairs.data_vars)
    # spheres of radius 5 mm: the centres of touching pairs are < 10 mm apart
    assert float(pairs.distance.max()) < 0.01
    walls = open_contacts(CONTACTS / "meshGran_10000.vtm", kind="wall")
    assert walls.attrs["contact_kind"] == "wall" and walls.sizes["contact"] == 15
    assert walls.triangle.dtype == np.int64 and set(walls.wall.values.tolist()) == {0}
    assert bool(walls.i.isnull().all())  # LIGGGHTS does not write the particle id here
    assert float(walls.distance.max()) <= 0.005


def test_wall_contacts():
    ds = open_contacts(CONTACTS / "wallcontacts.local")
    assert ds.attrs["contact_kind"] == "wall"
    assert ds.ncontacts.values.tolist() == [0, 227, 263]
    assert "j" not in ds and {"wall", "triangle", "i"} <= set(ds.data_vars)
    assert ds.triangle.dtype == np.int64 and set(ds.wall.values.tolist()) == {0}
    assert int(ds.triangle.min()) >= 0 and int(ds.triangle.max()) < 1616
    # the contact point lies within one radius (1.5 or 2.5 mm) of the centre
    assert float(ds.distance.max()) <= 0.0025 and float(ds.distance.min()) > 0
    raw = _raw_rows(CONTACTS / "wallcontacts.local", 18)
    assert sorted(ds.i.values.tolist()) == sorted(raw[:, 15].astype(int).tolist())
    with_deck = open_contacts(CONTACTS / "wallcontacts.local", deck=CONTACTS / "in.chute_wear")
    xr.testing.assert_identical(with_deck, ds)


def test_swap_moves_torque_to_the_other_lever_arm(tmp_path):
    # particle 5 (r = 1) at the origin, particle 2 (r = 0.6) at x = 1.5: overlap 0.1
    # written as (i=5, j=2) with the tangential force on 5 along +y
    lever_5, lever_2 = 1.0 - 0.05, 0.6 - 0.05
    row = [0, 0, 0, 1.5, 0, 0] + [0] * 6 + [5, 2, 0] + [1, 1, 0, 1, 0, 0, 0, 1, 0]
    row += [0, 0, lever_5] + [0.1, 0.2, 0.3] + [0.02, 0.1]
    path = _write_local(tmp_path / "p.local", [row], 32)
    ds = open_contacts(path)
    assert (int(ds.i[0]), int(ds.j[0])) == (2, 5)
    np.testing.assert_allclose(ds.position_i.values[0], [1.5, 0, 0])
    np.testing.assert_allclose(ds.force.values[0], [-1, -1, 0])
    np.testing.assert_allclose(ds.normal.values[0], [-1, 0, 0])
    # torque on 2: (-lever_2 n) x (-F_t) with n = +x, F_t = +y
    np.testing.assert_allclose(ds.torque.values[0], [0, 0, lever_2])
    np.testing.assert_allclose(ds.history.values[0], [-0.1, -0.2, -0.3])


def test_repeated_pair_is_kept_once(tmp_path):
    row = [0, 0, 0, 1, 0, 0] + [0] * 6 + [1, 2, 0] + [0] * 17
    twin = [1, 0, 0, 0, 0, 0] + [0] * 6 + [2, 1, 0] + [0] * 17
    path = _write_local(tmp_path / "p.local", [row, twin], 32)
    with pytest.warns(UserWarning, match="repeat a pair"):
        ds = open_contacts(path)
    assert ds.sizes["contact"] == 1
    assert ds.ncontacts.values.tolist() == [1]


def test_per_processor_files_of_one_step_are_merged(tmp_path):
    # `dump local ... pairs.%.local` under mpirun -np 2: one file per rank, same step;
    # with newton off a pair across the processor boundary is in both files
    def row(a, b):
        return [0, 0, 0, 1, 0, 0] + [0] * 6 + [a, b, 0] + [0] * 17

    _write_local(tmp_path / "pairs.0.local", [row(1, 2), row(3, 4)], 32, step=500)
    _write_local(tmp_path / "pairs.1.local", [row(4, 3), row(5, 6)], 32, step=500)
    with pytest.warns(UserWarning, match="repeat a pair"):
        ds = open_contacts(str(tmp_path / "pairs.*.local"))
    assert ds.step.values.tolist() == [500] and ds.ncontacts.values.tolist() == [3]
    assert list(zip(ds.i.values.tolist(), ds.j.values.tolist(), strict=True)) == [
        (1, 2),
        (3, 4),
        (5, 6),
    ]
    assert ds.frame.values.tolist() == [0, 0, 0]


def test_keywords_subset_without_deck(tmp_path):
    path = _write_local(tmp_path / "p.local", [[4, 3, 0, 0.5, 0, 0], [1, 2, 0, 0, 1, 0]], 6)
    ds = open_contacts(path, keywords="force id")
    assert ds.i.values.tolist() == [1, 3] and ds.j.values.tolist() == [2, 4]
    np.testing.assert_allclose(ds.force.values, [[0, 1, 0], [-0.5, 0, 0]])


def test_empty_rank_file_is_skipped(tmp_path):
    # LIGGGHTS 3.8 under mpirun -np 2 left pairs.1.local empty (0 bytes)
    row = [0, 0, 0, 1, 0, 0] + [0] * 6 + [1, 2, 0] + [0] * 17
    _write_local(tmp_path / "pairs.0.local", [row], 32, step=500)
    (tmp_path / "pairs.1.local").write_text("")
    with pytest.warns(UserWarning, match="empty file"):
        ds = open_contacts(str(tmp_path / "pairs.*.local"))
    assert ds.sizes["contact"] == 1
    with pytest.raises(LocalFormatError, match="pairs.1.local"):
        open_contacts(tmp_path / "pairs.1.local")


def test_multiple_files_in_timestep_order(tmp_path):
    base = [0, 0, 0, 1, 0, 0] + [0] * 6 + [1, 2, 0] + [0] * 17
    a = _write_local(tmp_path / "c_200.local", [base], 32, step=200)
    other = base[:12] + [3, 4, 0] + base[15:]
    b = _write_local(tmp_path / "c_100.local", [base, other], 32, step=100)
    ds = open_contacts(str(tmp_path / "c_*.local"), progress=False)
    assert ds.step.values.tolist() == [100, 200]
    assert ds.frame.values.tolist() == [0, 0, 1]
    assert ds.attrs["source"].split("\n") == [str(b), str(a)]


def test_contact_layout_table():
    # a compute with no keywords: pos vel id force torque history contactArea (25 columns)
    layout = contact_layout()
    assert len(layout) == 25
    assert layout[12:15] == [("i", None), ("j", None), ("periodic", None)]
    assert layout[15:18] == [("force", "x"), ("force", "y"), ("force", "z")]
    assert layout[18] == ("torque", "x") and layout[24] == ("contact_area", None)
    every = contact_layout(ALL_KEYWORDS)
    assert len(every) == 33 and every[30:] == [
        ("contact_area", None),
        ("overlap", None),
        ("heat_flux", None),
    ]
    wall = contact_layout("force id vel pos", kind="wall")
    assert wall[0] == ("contact_point", "x") and wall[12:15] == [
        ("wall", None),
        ("triangle", None),
        ("i", None),
    ]
    with pytest.raises(ValueError, match="unknown"):
        contact_layout("pos spin")


def test_compute_without_keywords_in_the_deck(tmp_path):
    deck = tmp_path / "in.deck"
    deck.write_text(
        "compute pgl all pair/gran/local\ndump d all local 100 pairs.local c_pgl[1] &\n  c_pgl[2]\n"
    )
    row = [0, 0, 0, 1, 0, 0] + [0] * 6 + [1, 2, 0] + [3, 0, 0] + [0, 0, 0.5] + [7, 8, 9] + [4e-6]
    path = _write_local(tmp_path / "pairs.local", [row], 25)
    for ds in (open_contacts(path, deck=deck), open_contacts(path)):  # deck, or the column count
        np.testing.assert_allclose(ds.force.values[0], [3, 0, 0])
        np.testing.assert_allclose(ds.torque.values[0], [0, 0, 0.5])
        np.testing.assert_allclose(ds.history.values[0], [7, 8, 9])
        assert ds.contact_area.values[0] == 4e-6
        assert "overlap" not in ds and "force_normal" not in ds


def test_periodic_pair_uses_the_minimum_image(tmp_path):
    # LIGGGHTS remaps both centres into the box [-1, 1]: a pair across the x face
    row = [-0.99, 0, 0, 0.985, 0, 0] + [0] * 6 + [1, 2, 1] + [0] * 17
    ds = open_contacts(_write_local(tmp_path / "p.local", [row], 32))
    assert int(ds.periodic[0]) == 1
    assert float(ds.distance[0]) == pytest.approx(0.025)
    np.testing.assert_allclose(ds.normal.values[0], [-1, 0, 0])


def test_swap_torque_from_force_and_positions(tmp_path):
    # only pos id force torque: the tangential force comes from force and normal
    lever_5, lever_2 = 1.0 - 0.05, 0.6 - 0.05
    row = [0, 0, 0, 1.5, 0, 0] + [5, 2, 0] + [-2, 1, 0] + [0, 0, lever_5]
    path = _write_local(tmp_path / "p.local", [row], 15)
    ds = open_contacts(path, keywords="pos id force torque")
    np.testing.assert_allclose(ds.torque.values[0], [0, 0, lever_2])
    np.testing.assert_allclose(ds.force.values[0], [2, -1, 0])
    no_geometry = open_contacts(
        _write_local(tmp_path / "q.local", [row[6:]], 9), keywords="id force torque"
    )
    assert bool(no_geometry.torque.isnull().all())  # unknown without the lever arms


def test_netcdf_round_trip(pairs, tmp_path):
    pairs.to_netcdf(tmp_path / "c.nc")
    with xr.open_dataset(tmp_path / "c.nc", engine=xr.backends.NetCDF4BackendEntrypoint) as back:
        xr.testing.assert_identical(back.load(), pairs)


def test_public_name():
    assert granxr.open_contacts is open_contacts


def _bad_locals():
    manifest = json.loads((DATA / "bad" / "manifest.json").read_text())
    return sorted(k for k, v in manifest["cases"].items() if v["kind"] == "local")


@pytest.mark.parametrize("name", _bad_locals())
def test_bad_local_files_raise_naming_the_file(name):
    path = DATA / "bad" / name
    with pytest.raises(LocalFormatError, match=re.escape(str(path))):
        open_contacts(path)


def test_error_names_frame_and_line(tmp_path):
    good = [0.0] * 12 + [1, 2, 0] + [0.0] * 17
    path = _write_local(tmp_path / "p.local", [good, good[:-1]], 32)
    with pytest.raises(LocalFormatError, match=r"frame 0 \(line 11\)"):
        open_contacts(path)


MULTISPHERE = CONTACTS / "multisphere"


@pytest.mark.parametrize("name", ["bodies_quat.local", "bodies.local"])
@pytest.mark.parametrize("with_deck", [False, True])
def test_per_body_multisphere_dump_is_refused(name, with_deck):
    # real LIGGGHTS: `compute msq all multisphere property quat` etc., one row per clump
    path = MULTISPHERE / name
    deck = MULTISPHERE / "in.multisphere_bodies" if with_deck else None
    with pytest.raises(LocalFormatError, match="per-body") as err:
        open_contacts(path, deck=deck)
    assert str(path) in str(err.value) and "multisphere" in str(err.value)
    if with_deck and name == "bodies_quat.local":
        assert "compute msq (multisphere property quat)" in str(err.value)


def test_quaternion_columns_are_refused_unless_the_layout_is_given(tmp_path):
    rows = [[0.9968, 0.0793, -0.0003, -0.0019]]
    path = _write_local(tmp_path / "q.local", rows, 4)
    with pytest.raises(LocalFormatError, match="a quaternion") as err:
        open_contacts(path)
    assert "position_j" in str(err.value) and str(path) in str(err.value)
    # force + contactArea is a real 4-column compute: with the keywords it is read
    ds = open_contacts(path, keywords="force contactArea")
    np.testing.assert_allclose(ds.force.values[0], rows[0][:3])
    assert float(ds.contact_area[0]) == rows[0][3]


def test_vector_column_and_mixed_computes_are_refused(tmp_path):
    head = (
        "ITEM: TIMESTEP\n500\nITEM: NUMBER OF ENTRIES\n1\nITEM: BOX BOUNDS ff ff ff\n"
        "0 1\n0 1\n0 1\nITEM: ENTRIES "
    )
    (tmp_path / "m.local").write_text(head + "c_msm \n0.00014 \n")
    with pytest.raises(LocalFormatError, match=r"c_msm is a local vector"):
        open_contacts(tmp_path / "m.local")
    (tmp_path / "x.local").write_text(head + "c_a[1] c_b[1] \n1 2 \n")
    with pytest.raises(LocalFormatError, match=r"columns of 2 computes \(a, b\)"):
        open_contacts(tmp_path / "x.local", keywords="contactArea")


def test_whole_vectors_of_a_guessed_layout_still_open(tmp_path):
    # `dump local ... c_pgl[16] c_pgl[17] c_pgl[18]`: the force of a full compute
    text = _write_local(tmp_path / "f.local", [[1, 2, 3]], 3).read_text()
    text = text.replace("c_pgl[1] c_pgl[2] c_pgl[3]", "c_pgl[16] c_pgl[17] c_pgl[18]")
    (tmp_path / "f.local").write_text(text)
    ds = open_contacts(tmp_path / "f.local")
    np.testing.assert_allclose(ds.force.values, [[1, 2, 3]])


def _real_local_files():
    return sorted(
        str(p.relative_to(DATA))
        for p in DATA.rglob("*")
        if p.is_file()
        and "bad" not in p.parts
        and "multisphere" not in p.parts
        and b"ITEM: NUMBER OF ENTRIES" in p.read_bytes()[:200]
    )


@pytest.mark.parametrize("name", _real_local_files())
def test_every_real_contact_dump_still_opens(name):
    ds = open_contacts(DATA / name)
    assert ds.sizes["contact"] > 0 and ds.attrs["contact_kind"] in ("pair", "wall")
    assert "i" in ds


def _write_local(path, rows, n_columns, step=1000):
    names = " ".join(f"c_pgl[{k}]" for k in range(1, n_columns + 1))
    text = (
        f"ITEM: TIMESTEP\n{step}\nITEM: NUMBER OF ENTRIES\n{len(rows)}\n"
        f"ITEM: BOX BOUNDS ff ff ff\n-1 1\n-1 1\n-1 1\nITEM: ENTRIES {names} \n"
    )
    text += "".join(" ".join(f"{v:g}" for v in row) + " \n" for row in rows)
    path.write_text(text)
    return path
