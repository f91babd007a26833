"""PyGran features granxr lacked (issue 18, item 8), checked against brute force and PyGran.

Type-resolved coordination (``coon(binary)``), the overlap filter (``Neighbors.filter``),
``computeMass/Volume/Radius``, hexahedral CFD-DEM meshes with ``avgCellData``, an hcp
lattice. PyGran's side runs where its call works (its ``Mesh`` needs the ``vtk`` module,
which is not installed here: the avgCellData formula is then written out from its source).
"""

from __future__ import annotations

import dask
import numpy as np
import pytest
import xarray as xr

import granxr
from granxr.analysis.cell_data import cell_average
from granxr.analysis.neighbors import coordination, overlap_filter, overlaps
from granxr.analysis.packing import packing_fraction
from granxr.analysis.properties import (
    bounding_volume,
    outer_radius,
    particle_mass,
    particle_volume,
)
from granxr.errors import MissingVariableError, VTKFormatError
from granxr.io.mesh import hexahedron_volume
from granxr.io.vtk.generic import write_vtk
from granxr.io.vtk.model import VTK_HEXAHEDRON, VTKData
from granxr.testing import hcp_lattice, make_trajectory, write_dump

SEEDS = [0, 1, 2]


class RaiseIfComputes:
    def __call__(self, dsk, keys, **kwargs):
        raise AssertionError("dask computed although the result should stay lazy")


def _pygran_particles(frame: xr.Dataset, *names: str):
    core = pytest.importorskip("pygran_analysis.core")
    data = {k: np.asarray(frame[k].values, float) for k in ("x", "y", "z", "radius", *names)}
    data["natoms"] = len(data["x"])
    return core.Particles(data=data, units="si")


def _brute_pairs(frame: xr.Dataset, limit=None):
    """All pairs (a < b, row indices) with distance < r_a + r_b (or < limit), minimum image."""
    pos = np.stack([frame[a].values for a in "xyz"], -1)
    ok = np.isfinite(pos[:, 0])
    r = frame["radius"].values
    d = pos[:, None, :] - pos[None, :, :]
    flags = [b.startswith("p") for b in frame.attrs.get("boundary", "ff ff ff").split()]
    width = frame["box_hi"].values - frame["box_lo"].values
    for k in range(3):
        if flags[k]:
            d[..., k] -= width[k] * np.round(d[..., k] / width[k])
    dist = np.sqrt((d**2).sum(-1))
    touch = dist < (r[:, None] + r[None, :] if limit is None else limit)
    touch &= ok[:, None] & ok[None, :]
    a, b = np.nonzero(np.triu(touch, 1))
    return a, b, dist[a, b]


# -- 1. coordination per type of the neighbour (coon(binary)) ------------------------------


@pytest.mark.parametrize("seed", SEEDS)
def test_coordination_by_type_is_the_brute_force_count_in_a_periodic_box(seed):
    ds = make_trajectory(n_particles=250, n_frames=2, seed=seed, n_types=3, boundary="pp pp ff")
    z = coordination(ds, by_type=True)
    assert z.dims == ("frame", "particle", "type_j")
    assert z.type_j.values.tolist() == [1, 2, 3]
    for f in range(2):
        frame = ds.isel(frame=f)
        t = frame["type"].values
        want = np.zeros((ds.sizes["particle"], 3))
        a, b, _ = _brute_pairs(frame)
        np.add.at(want, (a, t[b] - 1), 1)
        np.add.at(want, (b, t[a] - 1), 1)
        np.testing.assert_array_equal(z.isel(frame=f).values, want)
    xr.testing.assert_equal(z.sum("type_j"), coordination(ds))


@pytest.mark.parametrize("seed", SEEDS)
def test_coordination_by_type_matches_pygran_coon_binary(seed):
    equilibrium = pytest.importorskip("pygran_analysis.equilibrium")
    ds = make_trajectory(n_particles=200, n_frames=1, seed=seed)
    ds = ds.assign(type=ds.type * 0 + 1 + ds.particle % 2)  # 100 of each (PyGran needs it)
    frame = ds.isel(frame=0)
    t = frame["type"].values
    cutoff = 2 * float(frame.radius.max())  # PyGran's default neighbour cutoff
    z = coordination(ds, cutoff=cutoff, by_type=True).isel(frame=0)
    for type1, type2 in ((1, 2), (1, 1), (2, 2)):
        coon = equilibrium.Neighbors(_pygran_particles(frame, "type"), binary=True)
        got = coon.coon(type1, type2)
        np.testing.assert_array_equal(got[:, 0], z.values[t == type1, type2 - 1])
        np.testing.assert_array_equal(got[:, 1], z.values[t == type2, type1 - 1])
    assert z.sel(type_j=2).values[t == 1].sum() > 0  # the comparison saw some neighbours


def test_coordination_by_type_on_a_selection_counts_neighbour_types_outside_it():
    ds = make_trajectory(n_particles=300, n_frames=1, seed=4, n_types=2)
    full = coordination(ds, by_type=True)
    low = ds.gran.select("z < 5e-3")
    inside = low.x.notnull()
    zl = coordination(low, by_type=True)
    np.testing.assert_array_equal(zl.where(inside).values, full.where(inside).values)
    assert int(inside.sum()) < ds.sizes["particle"]
    only = coordination(low, by_type=True, among="selection")
    assert bool((only.fillna(0) <= zl.fillna(0)).all())
    assert float(only.sum()) < float(zl.sum())


def test_coordination_by_type_leaves_out_pairs_inside_one_clump_and_needs_type():
    ds = make_trajectory(n_particles=200, n_frames=1, seed=5)
    ds["mol"] = ds["particle"] // 2 + 1
    zb = coordination(ds, by_type=True, body="mol")
    xr.testing.assert_equal(zb.sum("type_j"), coordination(ds, body="mol").rename(zb.name))
    assert zb.attrs["body"] == "mol"
    with pytest.raises(MissingVariableError, match="type"):
        coordination(ds.drop_vars("type"), by_type=True)


# -- 2. the overlap filter (Neighbors.filter) ---------------------------------------------


@pytest.mark.parametrize("seed", SEEDS)
def test_overlap_filter_matches_pygran_neighbors_filter(seed):
    equilibrium = pytest.importorskip("pygran_analysis.equilibrium")
    ds = make_trajectory(n_particles=300, n_frames=1, seed=seed)
    frame = ds.isel(frame=0)
    for percent in (5.0, 30.0, 100.0):
        kept = equilibrium.Neighbors(_pygran_particles(frame)).filter(percent)
        mask = overlap_filter(ds, percent / 100).isel(frame=0).values
        assert 0 < mask.sum() < ds.sizes["particle"]
        np.testing.assert_array_equal(np.sort(kept.x), np.sort(frame.x.values[mask]))


@pytest.mark.parametrize("seed", SEEDS)
def test_overlap_filter_is_the_brute_force_rule_in_a_periodic_box(seed):
    ds = make_trajectory(n_particles=250, n_frames=2, seed=seed, boundary="pp pp pp")
    ds = ds.gran.select("x > 1e-3")  # some particles absent: they are never kept
    keep = ds.gran.overlap_filter(0.1, among="selection")
    for f in range(2):
        frame = ds.isel(frame=f)
        r = frame.radius.values
        a, b, dist = _brute_pairs(frame)
        bad = r[a] + r[b] - dist > 0.1 * r[a] * r[b] / (r[a] + r[b])
        want = frame.x.notnull().values.copy()
        want[a[bad]] = want[b[bad]] = False
        np.testing.assert_array_equal(keep.isel(frame=f).values, want)
    filtered = ds.gran.select(keep)
    left = overlaps(filtered, among="selection")
    assert left.sizes["contact"] > 0  # small overlaps stay
    # what is left overlaps by at most the limit (pairs of kept particles only)
    r = {int(p): float(v) for p, v in zip(ds.particle.values, ds.radius.values[0], strict=True)}
    ri, rj = np.array([r[i] for i in left.i.values]), np.array([r[j] for j in left.j.values])
    assert np.all(left.values <= 0.1 * ri * rj / (ri + rj) + 1e-15)


def test_overlap_filter_refuses_a_negative_fraction_and_needs_radius():
    ds = make_trajectory(n_particles=20, n_frames=1, seed=0)
    with pytest.raises(ValueError, match="fraction"):
        overlap_filter(ds, -0.1)
    with pytest.raises(MissingVariableError, match="radius"):
        overlap_filter(ds.drop_vars("radius"), 0.1)


# -- 3. computeMass / computeVolume / computeRadius ---------------------------------------


@pytest.mark.parametrize("seed", SEEDS)
def test_mass_volume_radius_match_pygran(seed):
    ds = make_trajectory(n_particles=150, n_frames=2, seed=seed, insert_over_time=True)
    for f in range(2):
        frame = ds.isel(frame=f)
        present = frame.x.notnull().values
        p = _pygran_particles(frame.isel(particle=np.flatnonzero(present)))
        np.testing.assert_allclose(
            particle_mass(frame, density=2500.0).values[present], p.computeMass(2500.0)
        )
        np.testing.assert_allclose(
            particle_volume(frame).values[present], p.computeMass(1.0), rtol=1e-15
        )
        for shape in ("box", "cylinder-x", "cylinder-y", "cylinder-z"):
            got = float(bounding_volume(frame, shape=shape))
            assert got == pytest.approx(p.computeVolume(shape), rel=1e-13)
        for n in (1, 10, 500):
            assert float(outer_radius(frame, n=n)) == pytest.approx(p.computeRadius(n), rel=1e-12)
        bulk = particle_mass(frame, density=2500.0).sum("particle") / bounding_volume(frame)
        assert float(bulk) == pytest.approx(p.computeDensity(2500.0), rel=1e-12)


def test_particle_mass_prefers_mass_and_density_then_raises():
    ds = make_trajectory(n_particles=10, n_frames=1, seed=0)  # has mass (density 2500)
    xr.testing.assert_equal(particle_mass(ds), ds["mass"].rename("mass"))
    np.testing.assert_allclose(particle_mass(ds, density=1000.0), ds["mass"] * 0.4)
    no_mass = ds.drop_vars("mass")
    with pytest.raises(MissingVariableError, match="mass"):
        particle_mass(no_mass)
    dens = no_mass.assign(density=no_mass.radius * 0 + 2500.0)
    np.testing.assert_allclose(particle_mass(dens), ds["mass"])
    assert particle_mass(dens).attrs["units"] == "kg"
    with pytest.raises(ValueError, match="density"):
        particle_mass(ds, density=-1.0)
    with pytest.raises(ValueError, match="shape"):
        bounding_volume(ds, shape="sphere")
    with pytest.raises(ValueError, match="n must"):
        outer_radius(ds, n=0)


def test_properties_stay_lazy_on_dask():
    ds = make_trajectory(n_particles=50, n_frames=4, seed=1).chunk({"frame": 2})
    with dask.config.set(scheduler=RaiseIfComputes()):
        out = [
            particle_volume(ds),
            ds.gran.particle_mass(density=2000.0),
            ds.gran.bounding_volume(shape="cylinder-z"),
            ds.gran.outer_radius(n=5),
        ]
        assert all(o.chunks is not None for o in out)
    eager = ds.compute()
    xr.testing.assert_allclose(out[3].compute(), outer_radius(eager, n=5))
    xr.testing.assert_allclose(out[2].compute(), bounding_volume(eager, shape="cylinder-z"))


# -- 4. hexahedral meshes and avgCellData -------------------------------------------------

_CUBE = np.array(
    [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]],
    float,
)

_HAND_WRITTEN = """# vtk DataFile Version 3.0
two hexahedra of a CFD grid
ASCII
DATASET UNSTRUCTURED_GRID
POINTS 12 float
0 0 0  1 0 0  1 1 0  0 1 0
0 0 1  1 0 1  1 1 1  0 1 1
3 0 0  3 1 0  3 0 1  3 1 1
CELLS 2 18
8 0 1 2 3 4 5 6 7
8 1 8 9 2 5 10 11 6
CELL_TYPES 2
12
12
CELL_DATA 2
SCALARS voidfraction float 1
LOOKUP_TABLE default
0.4 0.8
VECTORS U float
1 0 0 0 0 3
POINT_DATA 12
SCALARS p float
LOOKUP_TABLE default
0 1 2 3 4 5 6 7 8 9 10 11
"""


def test_open_mesh_reads_a_hand_written_hexahedral_grid_and_averages_like_pygran(tmp_path):
    path = tmp_path / "fluid_100.vtk"
    path.write_text(_HAND_WRITTEN)
    mesh = granxr.open_mesh(path)
    assert mesh.attrs["cell_type"] == "hexahedron"
    assert {d: mesh.sizes[d] for d in ("frame", "cell", "vertex")} == {
        "frame": 1,
        "cell": 2,
        "vertex": 8,
    }
    assert "area" not in mesh and "normal" not in mesh
    np.testing.assert_allclose(mesh.volume, [1.0, 2.0])
    np.testing.assert_allclose(mesh.voidfraction.isel(frame=0), [0.4, 0.8], rtol=1e-7)
    assert mesh.U.dims == ("frame", "cell", "spatial")
    assert mesh.p.isel(frame=0, cell=1).values.tolist() == [1, 8, 9, 2, 5, 10, 11, 6]
    assert int(mesh.timestep[0]) == 100
    # PyGran's avgCellData: sum(CellVol * v) / sum(CellVol), CellVol = the cell's bounding box
    pts = mesh.points.values
    box_vol = np.prod(pts.max(axis=1) - pts.min(axis=1), axis=-1)
    avg = mesh.gran.cell_average()
    assert set(avg.data_vars) == {"voidfraction", "U"}
    for name in ("voidfraction", "U"):
        v = mesh[name].isel(frame=0).values.astype(float)
        want = (box_vol * v.T).T.sum(axis=0) / box_vol.sum()
        np.testing.assert_allclose(avg[name].isel(frame=0), want, rtol=1e-7)
    assert float(avg.voidfraction[0]) == pytest.approx((0.4 + 2 * 0.8) / 3, rel=1e-7)
    assert cell_average(mesh, "voidfraction", weights=None).voidfraction[0] == pytest.approx(0.6)


@pytest.mark.parametrize("seed", SEEDS)
def test_hexahedron_volume_is_exact_for_affine_cells_and_frusta(seed):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(3, 3))
    cells = _CUBE @ a.T + rng.normal(size=3)
    assert float(hexahedron_volume(cells)) == pytest.approx(abs(np.linalg.det(a)), rel=1e-12)
    s, h = rng.uniform(0.2, 2.0), rng.uniform(0.5, 2.0)  # square frustum, sides 1 and s
    frustum = _CUBE.copy()
    frustum[4:, :2] = 0.5 + (frustum[4:, :2] - 0.5) * s
    frustum[:, 2] *= h
    want = h / 3 * (1 + s**2 + s)
    assert float(hexahedron_volume(frustum)) == pytest.approx(want, rel=1e-12)
    assert float(hexahedron_volume(frustum[[3, 2, 1, 0, 7, 6, 5, 4]])) == pytest.approx(want)


def _grid(n_cells: int, seed: int):
    """A row of n_cells skewed hexahedra sharing faces, with cell and point data."""
    rng = np.random.default_rng(seed)
    xs = np.arange(n_cells + 1, dtype=float)
    corners = np.array([[x, y, z] for x in xs for y in (0, 1) for z in (0, 1)])
    corners += rng.uniform(-0.2, 0.2, size=corners.shape)
    idx = {(i, y, z): 4 * i + 2 * y + z for i in range(n_cells + 1) for y in (0, 1) for z in (0, 1)}
    conn = [[idx[i + di, dy, dz] for di, dy, dz in _CUBE.astype(int)] for i in range(n_cells)]
    cell = {"voidfraction": rng.uniform(0.3, 1.0, n_cells), "U": rng.normal(size=(n_cells, 3))}
    point = {"p": rng.normal(size=len(corners))}
    return corners, np.array(conn), cell, point


@pytest.mark.parametrize("seed", SEEDS)
def test_hexahedral_grids_in_every_vtk_flavour_read_the_same_as_meshio(tmp_path, seed):
    meshio = pytest.importorskip("meshio")
    points, conn, cell, point = _grid(5, seed)
    files = []
    by_block = {k: [v] for k, v in cell.items()}
    m = meshio.Mesh(points, [("hexahedron", conn)], point_data=point, cell_data=by_block)
    for name, binary in (("ascii.vtk", False), ("binary.vtk", True), ("grid.vtu", True)):
        meshio.write(tmp_path / name, m, binary=binary)
        files.append(tmp_path / name)
    data = VTKData(
        kind="unstructured_grid",
        path="",
        points=points,
        connectivity=conn.ravel(),
        offsets=np.arange(0, conn.size + 1, 8),
        cell_types=np.full(len(conn), VTK_HEXAHEDRON, np.uint8),
        cell_data=cell,
        point_data=point,
    )
    for name, fmt, binary in (("granxr.vtk", "legacy", True), ("granxr.vtu", "xml", True)):
        write_vtk(tmp_path / name, data, format=fmt, binary=binary)
        files.append(tmp_path / name)
    for path in files:
        mesh = granxr.open_mesh(path)
        back = meshio.read(path)
        np.testing.assert_allclose(mesh.points.values, back.points[back.cells[0].data])
        np.testing.assert_allclose(mesh.points.values, points[conn])
        for k, v in cell.items():
            np.testing.assert_allclose(mesh[k].isel(frame=0), back.cell_data[k][0], err_msg=k)
            np.testing.assert_allclose(mesh[k].isel(frame=0), v)
        np.testing.assert_allclose(mesh.p.isel(frame=0), point["p"][conn])
        np.testing.assert_allclose(mesh.volume, hexahedron_volume(points[conn]))


def test_open_mesh_refuses_mixed_cells_and_a_series_mixing_cell_types(tmp_path):
    mixed = _HAND_WRITTEN.replace("CELL_TYPES 2\n12\n12", "CELL_TYPES 2\n12\n11")
    (tmp_path / "mixed.vtk").write_text(mixed)
    with pytest.raises(VTKFormatError, match=r"mixed\.vtk.*found types \[11, 12\]"):
        granxr.open_mesh(tmp_path / "mixed.vtk")
    (tmp_path / "m_1.vtk").write_text(_HAND_WRITTEN)
    triangles = VTKData(
        kind="polydata",
        path="",
        points=_CUBE[:3],
        connectivity=np.array([0, 1, 2, 0, 2, 1]),
        offsets=np.array([0, 3, 6]),
        cell_types=np.array([5, 5], np.uint8),
    )
    write_vtk(tmp_path / "m_2.vtk", triangles)  # 2 triangles after 2 hexahedra
    with pytest.raises(VTKFormatError, match="2 triangles, but the first frame .* has 2 hexahedra"):
        granxr.open_mesh(tmp_path / "m_*.vtk")


def test_a_moving_hexahedral_series_has_volumes_per_frame(tmp_path):
    points, conn, cell, point = _grid(3, 0)
    for step, scale in ((10, 1.0), (20, 2.0)):
        data = VTKData(
            kind="unstructured_grid",
            path="",
            points=points * scale,
            connectivity=conn.ravel(),
            offsets=np.arange(0, conn.size + 1, 8),
            cell_types=np.full(len(conn), VTK_HEXAHEDRON, np.uint8),
            cell_data={"voidfraction": cell["voidfraction"] * scale},
        )
        write_vtk(tmp_path / f"grid_{step}.vtk", data, binary=True)
    mesh = granxr.open_mesh(tmp_path / "grid_*.vtk")
    assert mesh.volume.dims == ("frame", "cell")
    np.testing.assert_allclose(mesh.volume.isel(frame=1), 8 * mesh.volume.isel(frame=0))
    avg = cell_average(mesh)
    v0 = mesh.volume.isel(frame=0).values
    want0 = (v0 * cell["voidfraction"]).sum() / v0.sum()
    np.testing.assert_allclose(avg.voidfraction, [want0, 2 * want0], rtol=1e-12)


# -- 5. hcp ------------------------------------------------------------------------------


@pytest.mark.parametrize("cells", [3, (3, 2, 4)])
def test_hcp_lattice_packs_at_0_7405_with_12_contacts(cells):
    ds = hcp_lattice(cells=cells, spacing=2e-3, n_frames=2)
    n = np.broadcast_to(cells, 3)
    assert ds.sizes["particle"] == 4 * int(np.prod(n))
    phi = packing_fraction(ds)
    np.testing.assert_allclose(phi, np.pi / (3 * np.sqrt(2)), rtol=1e-12)
    assert round(float(phi[0]), 4) == 0.7405
    z = coordination(ds, skin=1e-9)
    assert set(np.unique(z.values).tolist()) == {12.0}
    apart = hcp_lattice(cells=cells, spacing=2e-3, radius=0.99e-3)
    assert float(coordination(apart, skin=1.9e-5).max()) == 0  # gaps of 2e-5


def _shells(pos, k, box=None):
    d = pos - pos[k]
    if box is not None:
        d -= box * np.round(d / box)
    dist = np.sort(np.sqrt((d**2).sum(-1)))[1:]
    return dist[:20]


def test_hcp_lattice_has_pygran_hcp_neighbour_shells_and_differs_from_fcc():
    generator = pytest.importorskip("pygran_analysis.generator")
    radius = 0.5
    theirs = generator.hcp(6**3, radius)
    pos = np.stack([theirs.x, theirs.y, theirs.z], -1)
    assert np.all(pos[125:] == 0)  # PyGran fills int(216 ** (1/3))^3 = 5^3 sites, the rest at 0
    pos = pos[:125]
    centre = np.argmin(((pos - pos.mean(0)) ** 2).sum(-1))  # an interior particle
    ds = hcp_lattice(cells=4, spacing=2 * radius).isel(frame=0)
    mine = np.stack([ds[a].values for a in "xyz"], -1)
    box = ds.box_hi.values - ds.box_lo.values
    for k in (0, 1, 2, 3):  # every basis site
        np.testing.assert_allclose(_shells(mine, k, box), _shells(pos, centre), rtol=1e-12)
    want = [1.0] * 12 + [np.sqrt(2)] * 6 + [np.sqrt(8 / 3)] * 2  # fcc has no sqrt(8/3) shell
    np.testing.assert_allclose(_shells(mine, 0, box), want, rtol=1e-12)


def test_by_type_and_overlap_filter_agree_between_id_and_row_alignment(tmp_path):
    ds = make_trajectory(n_particles=200, n_frames=2, seed=3, insert_over_time=True)
    write_dump(ds, tmp_path / "t.dump")
    by_id = granxr.open_trajectory(tmp_path / "t.dump")
    by_row = granxr.open_trajectory(tmp_path / "t.dump", align="row")
    z_id, z_row = coordination(by_id, by_type=True), coordination(by_row, by_type=True)
    k_id, k_row = overlap_filter(by_id, 0.05), overlap_filter(by_row, 0.05)
    for f in range(2):
        rows = by_row.x.isel(frame=f).notnull().values
        ids = by_row.id.isel(frame=f).values[rows]
        want = z_id.isel(frame=f).sel(particle=ids).values
        np.testing.assert_array_equal(z_row.isel(frame=f).values[rows], want)
        kept = k_id.isel(frame=f).sel(particle=ids).values
        np.testing.assert_array_equal(k_row.isel(frame=f).values[rows], kept)
    assert int(k_id.sum()) < int(by_id.x.notnull().sum())


def test_a_hexahedral_grid_is_sniffed_as_a_mesh_and_refused_by_open_trajectory(tmp_path):
    from granxr.errors import FormatError
    from granxr.io.sniff import sniff

    path = tmp_path / "fluid.vtk"
    path.write_text(_HAND_WRITTEN)
    assert sniff(path).kind == "vtk-mesh"
    refused = r"fluid\.vtk.*hexahedra\); read it with granxr.open_mesh"
    with pytest.raises(FormatError, match=refused):
        granxr.open_trajectory(path)
