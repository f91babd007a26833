"""A deliberately naive dump parser: the oracle the trajectory tests compare against."""

from __future__ import annotations

import numpy as np


def naive_frames(path):
    """List of dicts (timestep, n, box, columns, rows) read line by line with str.split."""
    with open(path) as fh:
        lines = fh.read().splitlines()
    frames, i = [], 0
    while i < len(lines):
        assert lines[i].strip() == "ITEM: TIMESTEP", (path, i)
        step = int(lines[i + 1])
        i += 2
        if lines[i].startswith("ITEM: LABEL"):
            i += 2
        n = int(lines[i + 1])
        i += 2
        box = [[float(v) for v in lines[i + 1 + d].split()] for d in range(3)]
        i += 4
        columns = lines[i].split()[2:]
        i += 1
        rows = [lines[i + k].split() for k in range(n)]
        i += n
        frames.append({"timestep": step, "n": n, "box": box, "columns": columns, "rows": rows})
    return frames


def column(frame, name, dtype=float):
    j = frame["columns"].index(name)
    return np.array([dtype(r[j]) for r in frame["rows"]])


# ---------------------------------------------------------------------------
# the corpus copies, against the MANIFEST facts and this oracle

from pathlib import Path  # noqa: E402

import pytest  # noqa: E402

import granxr  # noqa: E402
from granxr.io.dump.index import index_file  # noqa: E402

TRAJ = Path(__file__).parent / "data" / "traj"

# (file, timestep:N pairs, columns) as listed in the corpus MANIFESTs
MANIFEST = {
    "packing/dump.packing": (
        [(7000 * k, 338) for k in range(1, 11)],
        "id type x y z radius diameter mass",
    ),
    "insert_stream/dump.stream": (
        # N is 300/600/900/1200 after the insertions at steps 1, 30001, 60001, 90001
        [(s, 300 * (1 + (s - 1) // 30000)) for s in range(5000, 100001, 5000)],
        "id type type x y z ix iy iz vx vy vz fx fy fz omegax omegay omegaz radius",
    ),
    "contactModels/dump.newModels": (
        # the first two whole frames of the MANIFEST's 0:0, 5000:1800, 50000:1800 (cut for size)
        [(0, 0), (5000, 1800)],
        "id type type x y z vx vy vz fx fy fz omegax omegay omegaz radius mass c_cn c_ken "
        "c_str[1] c_str[2] c_str[3] f_avgv[1] f_avgv[2] f_avgv[3]",
    ),
    # whole frames 1-3, 10, 18-20 of the MANIFEST list (the file was cut to keep the tests small)
    "chute_wear/dump.chute": (
        [
            (5000, 64),
            (10000, 127),
            (15000, 192),
            (50000, 638),
            (90000, 844),
            (95000, 853),
            (100000, 827),
        ],
        "id type type x y z ix iy iz vx vy vz fx fy fz omegax omegay omegaz radius mass c_ke",
    ),
}


@pytest.mark.parametrize("name", sorted(MANIFEST))
def test_corpus_frames_counts_columns(name):
    frames, columns = MANIFEST[name]
    path = TRAJ / name
    naive = naive_frames(path)
    assert [(f["timestep"], f["n"]) for f in naive] == frames
    assert " ".join(naive[0]["columns"]) == columns
    idx = index_file(path)
    assert list(zip(idx.timesteps.tolist(), idx.counts.tolist(), strict=True)) == frames
    assert " ".join(idx.columns) == columns


@pytest.mark.parametrize("name", sorted(MANIFEST))
def test_corpus_values_match_naive_parse(name):
    path = TRAJ / name
    naive = naive_frames(path)
    ds = granxr.open_trajectory(path).load()
    assert ds.sizes["frame"] == len(naive)
    for k, frame in enumerate(naive):
        if frame["n"] == 0:
            assert int(ds.natoms[k]) == 0
            continue
        ids = column(frame, "id", int)
        for name_ in ("x", "vz", "radius", "type", "c_ke", "f_avgv[3]", "mass"):
            if name_ not in frame["columns"]:
                continue
            expected = column(frame, name_, float)
            got = ds[name_].isel(frame=k).sel(particle=ids).values
            np.testing.assert_array_equal(got, expected)
        np.testing.assert_array_equal(ds.box_lo.values[k], [b[0] for b in frame["box"]])
        np.testing.assert_array_equal(ds.box_hi.values[k], [b[1] for b in frame["box"]])
        absent = np.setdiff1d(ds.particle.values, ids)
        if len(absent):
            assert np.isnan(ds.x.isel(frame=k).sel(particle=absent).values).all()


def test_corpus_first_rows_from_manifest():
    ds = granxr.open_trajectory(TRAJ / "chute_wear/dump.chute")
    # first data row: `2 1 1 -0.0208226 -0.00599195 -0.00834213 0 0 0 0 0 -1.46445 ...`
    row = ds.isel(frame=0).sel(particle=2)
    assert float(row.x) == -0.0208226 and float(row.vz) == -1.46445
    assert float(row.c_ke) == 0.000175457 and int(row.type) == 1
    packing = granxr.open_trajectory(TRAJ / "packing/dump.packing")
    row = packing.isel(frame=0).sel(particle=131)
    assert float(row.diameter) == 0.0104735 and float(row.mass) == 0.0015039


def test_corpus_changing_box_and_decreasing_n():
    stream = granxr.open_trajectory(TRAJ / "insert_stream/dump.stream")
    zlo = stream.box_lo.sel(spatial="z").values
    assert zlo[0] == -0.05 and zlo[-1] == -4.58376 and len(np.unique(zlo)) > 5
    chute = granxr.open_trajectory(TRAJ / "chute_wear/dump.chute")
    assert chute.natoms.values[-2:].tolist() == [853, 827]  # particles leave the box
    assert chute.sizes["particle"] > 853  # the union of ids over all frames


def test_corpus_local_dumps():
    from granxr.io.dump import read_local

    # MANIFEST: pairs.local 0:0, 5000:159, 10000:750 (32 columns c_pgl[1..32])
    frames = read_local(TRAJ / "contactModels/pairs.local")
    assert [(f.timestep, len(f.values)) for f in frames] == [(0, 0), (5000, 159), (10000, 750)]
    assert frames[1].columns == tuple(f"c_pgl[{k}]" for k in range(1, 33))
    # MANIFEST: pairs_ids.50000 50000:4812, `index c_pgl[13] c_pgl[14] c_pgl[15]`,
    # first row `1 1173 536 0`, rows ascending by index
    (ids,) = read_local(TRAJ / "contactModels/pairs_ids.50000")
    assert ids.timestep == 50000 and ids.values.shape == (4812, 4)
    assert ids.columns == ("index", "c_pgl[13]", "c_pgl[14]", "c_pgl[15]")
    assert ids.values[0].tolist() == [1, 1173, 536, 0]
    assert (np.diff(ids.values[:, 0]) > 0).all()
    np.testing.assert_array_equal(ids.box_hi, [0.05, 0.05, 0.15])
