"""force_chains (Peters et al. 2005) and particle_stress."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

import granxr
from granxr.analysis.forcechains import force_chains, particle_stress


def make_contacts(i, j, normal, force, distance=None, frame=None):
    n = len(i)
    data = {
        "i": ("contact", np.asarray(i)),
        "j": ("contact", np.asarray(j)),
        "normal": (("contact", "spatial"), np.asarray(normal, float)),
        "distance": ("contact", np.ones(n) if distance is None else np.asarray(distance, float)),
        "force": (("contact", "spatial"), np.asarray(force, float)),
    }
    coords = {"frame": ("contact", np.zeros(n, int) if frame is None else np.asarray(frame))}
    return xr.Dataset(data, coords=coords)


def column(ids, lateral_ids, axis=(0.0, 0, 1), load=1.0):
    """A loaded straight column plus one lightly pressed side neighbour per grain."""
    axis = np.asarray(axis, float)
    side = np.cross(axis, [1.0, 0.3, 0.1])
    side /= np.linalg.norm(side)
    i = list(ids[:-1]) + list(ids)
    j = list(ids[1:]) + list(lateral_ids)
    normal = [axis] * (len(ids) - 1) + [side] * len(ids)
    force = [-load * axis] * (len(ids) - 1) + [-0.01 * side] * len(ids)
    return i, j, normal, force


def test_straight_column_is_one_chain_side_contacts_are_not():
    c = make_contacts(*column([1, 2, 3, 4, 5], [11, 12, 13, 14, 15]))
    assert force_chains(c).values.tolist() == [0] * 4 + [-1] * 5


def test_result_does_not_depend_on_which_particle_is_i():
    i, j, normal, force = column([1, 2, 3, 4], [11, 12, 13, 14], axis=(0.6, 0, 0.8))
    c = make_contacts(i, j, normal, force)
    swapped = make_contacts(j, i, -np.asarray(normal), -np.asarray(force))
    assert np.array_equal(force_chains(c).values, force_chains(swapped).values)


def test_bent_path_is_not_a_chain():
    # 1-2 along z, 2-3 along x: grain 2's principal direction cannot serve both
    c = make_contacts(
        [1, 2, 1, 2, 3],
        [2, 3, 11, 12, 13],
        [[0, 0, 1], [1, 0, 0], [0, 1, 0], [0, 1, 0], [0, 1, 0]],
        [[0, 0, -1], [-1, 0, 0], [0, -0.01, 0], [0, -0.01, 0], [0, -0.01, 0]],
    )
    assert np.all(force_chains(c).values == -1)


def test_two_columns_are_two_chains_numbered_by_first_contact():
    a = column([1, 2, 3], [11, 12, 13])
    b = column([21, 22, 23, 24], [31, 32, 33, 34], axis=(1.0, 0, 0))
    # put column b's contacts first
    parts = [np.concatenate([np.asarray(b[k]), np.asarray(a[k])]) for k in range(4)]
    chain = force_chains(make_contacts(*parts)).values
    assert chain[:3].tolist() == [0, 0, 0] and chain[7:9].tolist() == [1, 1]
    assert np.all(chain[3:7] == -1) and np.all(chain[9:] == -1)


def test_min_particles_and_frames_are_independent():
    i, j, normal, force = column([1, 2], [11, 12])
    c = make_contacts(i, j, normal, force)
    assert force_chains(c).values[0] == -1
    assert force_chains(c, min_particles=2).values[0] == 0
    # the same column in two frames: chain 0 in each frame
    i2, j2, n2, f2 = column([1, 2, 3], [11, 12, 13])
    both = make_contacts(i2 + i2, j2 + j2, n2 + n2, f2 + f2, frame=[0] * 5 + [1] * 5)
    assert force_chains(both).values.tolist() == [0, 0, -1, -1, -1] * 2


def test_bad_arguments():
    c = make_contacts(*column([1, 2, 3], [11, 12, 13]))
    with pytest.raises(ValueError, match="angle"):
        force_chains(c, angle=0)
    with pytest.raises(KeyError, match="force"):
        force_chains(c.drop_vars("force"))


@pytest.fixture
def real(data_dir):
    path = data_dir / "neighbors"
    return (
        granxr.open_contacts(path / "pairs.local", progress=False),
        granxr.open_trajectory(path / "dump.newModels"),
    )


def test_particle_stress_matches_liggghts_stress_atom(real):
    contacts, particles = real
    step = contacts.isel(contact=np.flatnonzero(contacts.timestep.values == 5000))
    ids, stress = particle_stress(step)  # volume 1, contact point halfway: LAMMPS' virial
    one = particles.sel(frame=particles.frame[particles.timestep == 5000].item(), particle=ids)
    # LIGGGHTS compute stress/atom: -(m v v + W), W the per-atom virial (pressure x volume)
    velocity = np.stack([one[v].values for v in ("vx", "vy", "vz")], axis=1)
    virial = (
        -np.stack([one[f"c_str[{k}]"].values for k in (1, 2, 3)], axis=1)
        - one.mass.values[:, None] * velocity**2
    )
    mine = np.stack([stress[:, k, k] for k in range(3)], axis=1)
    rel = np.abs(mine - virial).max(axis=1) / np.abs(virial).max(axis=1)
    # dumps hold 6 digits and grains touching walls carry a wall virial we do not see
    assert np.median(rel) < 2e-3
    assert np.mean(rel < 1e-2) > 0.85


def test_chains_on_real_contacts_satisfy_the_criterion(real):
    contacts, _ = real
    chain = contacts.gran.force_chains()
    assert chain.dims == ("contact",) and "frame" in chain.coords
    for f in np.unique(contacts.frame.values):
        rows = np.flatnonzero(contacts.frame.values == f)
        one = contacts.isel(contact=rows)
        ch = chain.values[rows]
        ids, stress = particle_stress(one)
        values, vectors = np.linalg.eigh(stress)
        strong = dict(
            zip(ids.tolist(), (values[:, -1] > values[:, -1].mean()).tolist(), strict=True)
        )
        e1 = dict(zip(ids.tolist(), vectors[:, :, -1], strict=True))
        for k in np.flatnonzero(ch >= 0):
            a, b = int(one.i[k]), int(one.j[k])
            n = one.normal.values[k]
            assert strong[a] and strong[b]
            assert abs(n @ e1[a]) >= np.cos(np.radians(45)) - 1e-12
            assert abs(n @ e1[b]) >= np.cos(np.radians(45)) - 1e-12
        # linear: a particle has at most two chain contacts; each chain >= 3 particles
        members = np.concatenate([one.i.values[ch >= 0], one.j.values[ch >= 0]])
        assert np.bincount(members.astype(int)).max(initial=0) <= 2
        for cid in np.unique(ch[ch >= 0]):
            sel = ch == cid
            assert len(np.unique(np.r_[one.i.values[sel], one.j.values[sel]])) >= 3
    assert (chain >= 0).sum() > 0
    # independent of the row order (5 shuffles): the same partition into chains in each frame
    # (ids are numbered per frame, so a chain is identified by (frame, id))
    frame = contacts["frame"].values
    for seed in range(5):
        perm = np.random.default_rng(seed).permutation(contacts.sizes["contact"])
        shuffled = force_chains(contacts.isel(contact=perm)).values
        same_partition = {}
        for f, a, b in zip(frame[perm], chain.values[perm], shuffled, strict=True):
            assert (a >= 0) == (b >= 0)
            if a >= 0:
                assert same_partition.setdefault((f, a), b) == b
        # and distinct chains of a frame stay distinct
        assert len({(f, b) for (f, _), b in same_partition.items()}) == len(same_partition)
