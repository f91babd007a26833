"""Force chains from contact forces, after Peters et al. (2005).

J. F. Peters, M. Muthuswamy, J. Wibowo and A. Tordesillas, "Characterization
of force chains in granular material", *Phys. Rev. E* 72, 041307 (2005),
doi:10.1103/PhysRevE.72.041307. A force chain is a quasi-linear chain of
three or more particles along which stress is concentrated. Per frame:

1. Particle stress ``sigma_p = -(1/V_p) sum_c l_pc (x) f_pc`` (symmetrised)
   from the contact forces ``f_pc`` on particle ``p`` and the branch vectors
   ``l_pc`` from its centre to the contact point, so that compression is
   positive. Its largest eigenvalue is the major principal stress ``sigma_1``
   with direction ``e_1``.
2. A particle is *highly stressed* when ``sigma_1`` exceeds the mean
   ``sigma_1`` of the particles with contacts.
3. A contact between two highly stressed particles is a chain link when the
   branch vector is within ``angle`` (default 45°) of ``e_1`` of *both*
   particles. To keep chains linear, each particle keeps at most one link on
   each side of its ``e_1`` (the best aligned one; "the contact most nearly
   aligned with the major principal stress"), and a link must be kept by both
   of its particles.
4. Chains are the connected groups of links with at least ``min_particles``
   particles (three in the paper).

Without radii (``particles=None``) the contact point is taken halfway along
the branch and the particle volume is 1, i.e. the force-moment tensor
replaces the stress; for equal spheres this changes nothing.

Examples
--------
>>> import numpy as np
>>> import xarray as xr
>>> # a loaded vertical column 1-2-3-4, each grain also touching a lightly pressed neighbour
>>> i, j = [1, 2, 3, 1, 2, 3, 4], [2, 3, 4, 11, 12, 13, 14]
>>> normal = [[0.0, 0, 1]] * 3 + [[1.0, 0, 0]] * 4
>>> force = [[0.0, 0, -1]] * 3 + [[-0.01, 0, 0]] * 4  # on i: compressive
>>> c = xr.Dataset({"i": ("contact", i), "j": ("contact", j),
...                 "normal": (("contact", "spatial"), normal),
...                 "distance": ("contact", np.ones(7)),
...                 "force": (("contact", "spatial"), force)})
>>> force_chains(c).values.tolist()
[0, 0, 0, -1, -1, -1, -1]
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from granxr.analysis._frames import require_variables

__all__ = ["force_chains", "particle_stress"]


def _branch(contacts: xr.Dataset) -> np.ndarray:
    if "normal" in contacts and "distance" in contacts:
        return contacts["normal"].values * contacts["distance"].values[:, None]
    require_variables(
        contacts,
        ["position_i", "position_j"],
        "force chains (branch vectors)",
        hint="or normal and distance",
    )
    return contacts["position_j"].values - contacts["position_i"].values


def _radii(particles: xr.Dataset | None, ids: np.ndarray, frame) -> np.ndarray | None:
    if particles is None:
        return None
    rad = particles["radius"]
    if "frame" in rad.dims:
        rad = rad.sel(frame=frame)
    return np.asarray(rad.sel(particle=ids).values, float)


def particle_stress(contacts: xr.Dataset, particles: xr.Dataset | None = None):
    """Per-particle stress tensors of one frame of contacts (compression positive).

    Parameters
    ----------
    contacts : xarray.Dataset
        One frame of a contacts Dataset with ``force`` (on particle ``i``) and
        the branch (``normal`` and ``distance``, or positions).
    particles : xarray.Dataset, optional
        With ``radius`` (one frame, or ``frame`` matching the contacts' ``frame``).

    Returns
    -------
    ids : ndarray, shape (P,)
        The particles that have contacts.
    stress : ndarray, shape (P, 3, 3)

    Examples
    --------
    >>> import numpy as np, xarray as xr
    >>> c = xr.Dataset({"i": ("contact", [1]), "j": ("contact", [2]),
    ...                 "normal": (("contact", "spatial"), [[1.0, 0, 0]]),
    ...                 "distance": ("contact", [2.0]),
    ...                 "force": (("contact", "spatial"), [[-3.0, 0, 0]])})
    >>> ids, s = particle_stress(c)
    >>> ids.tolist(), s[0].diagonal().tolist()
    ([1, 2], [3.0, 0.0, 0.0])
    """
    require_variables(
        contacts,
        ["force"],
        "force chains",
        hint="from a dump local of compute pair/gran/local with the force keyword",
    )
    i = contacts["i"].values.astype(np.int64)
    j = contacts["j"].values.astype(np.int64)
    force = contacts["force"].values  # on particle i
    branch = _branch(contacts)  # centre i -> centre j
    ids, inv = np.unique(np.concatenate([i, j]), return_inverse=True)
    pi, pj = inv[: len(i)], inv[len(i) :]
    frame = np.unique(contacts["frame"].values)[0] if "frame" in contacts.coords and len(i) else 0
    rad = _radii(particles, ids, frame)
    if rad is None:
        share_i = np.full(len(i), 0.5)
        volume = np.ones(len(ids))
    else:
        share_i = rad[pi] / (rad[pi] + rad[pj])  # contact point on the line of centres
        volume = 4.0 / 3.0 * np.pi * rad**3
    # particle i: lever share_i*l, force f; particle j: lever -(1-share_i)*l, force -f
    moment = np.einsum("ca,cb->cab", branch, force)
    stress = np.zeros((len(ids), 3, 3))
    np.add.at(stress, pi, -share_i[:, None, None] * moment)
    np.add.at(stress, pj, -(1.0 - share_i)[:, None, None] * moment)
    stress = 0.5 * (stress + stress.transpose(0, 2, 1)) / volume[:, None, None]
    return ids, stress


def _frame_chains(contacts: xr.Dataset, particles, angle: float, min_particles: int) -> np.ndarray:
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n_contacts = contacts.sizes["contact"]
    chain = np.full(n_contacts, -1, dtype=np.int64)
    if n_contacts == 0:
        return chain
    ids, stress = particle_stress(contacts, particles)
    values, vectors = np.linalg.eigh(stress)
    sigma1, e1 = values[:, -1], vectors[:, :, -1]
    strong = sigma1 > sigma1.mean()

    i = contacts["i"].values.astype(np.int64)
    j = contacts["j"].values.astype(np.int64)
    pi, pj = np.searchsorted(ids, i), np.searchsorted(ids, j)
    branch = _branch(contacts)
    length = np.linalg.norm(branch, axis=1)
    unit = np.divide(branch, length[:, None], out=np.zeros_like(branch), where=length[:, None] > 0)
    cos_i = np.einsum("cd,cd->c", unit, e1[pi])  # branch as seen from i
    cos_j = -np.einsum("cd,cd->c", unit, e1[pj])  # branch as seen from j
    limit = np.cos(np.radians(angle))
    candidate = strong[pi] & strong[pj] & (np.abs(cos_i) >= limit) & (np.abs(cos_j) >= limit)

    # each particle keeps its best-aligned candidate on each side (+e1 / -e1)
    ends = np.concatenate([pi, pj])
    cosines = np.concatenate([cos_i, cos_j])
    contact_of = np.concatenate([np.arange(n_contacts)] * 2)
    ok = np.concatenate([candidate, candidate])
    ends, cosines, contact_of = ends[ok], cosines[ok], contact_of[ok]
    side = (cosines >= 0).astype(np.int64)
    order = np.lexsort([-np.abs(cosines), side, ends])
    slot = ends[order] * 2 + side[order]
    first = np.ones(len(order), dtype=bool)
    first[1:] = slot[1:] != slot[:-1]
    kept_votes = np.bincount(contact_of[order][first], minlength=n_contacts)
    link = kept_votes == 2  # kept by both of its particles

    if not link.any():
        return chain
    graph = coo_matrix((np.ones(link.sum()), (pi[link], pj[link])), shape=(len(ids), len(ids)))
    _, label = connected_components(graph, directed=False)
    size = np.bincount(label, minlength=label.max() + 1)
    linked_particles = np.zeros(len(ids), dtype=bool)
    linked_particles[pi[link]] = True
    linked_particles[pj[link]] = True
    particles_per_label = np.bincount(label[linked_particles], minlength=len(size))
    good = particles_per_label >= min_particles
    comp = label[pi]
    in_chain = link & good[comp]
    # renumber chains 0, 1, ... in order of their first contact
    _, new = np.unique(comp[in_chain], return_inverse=True)
    first_seen = np.full(new.max() + 1 if len(new) else 0, n_contacts)
    np.minimum.at(first_seen, new, np.flatnonzero(in_chain))
    rank = np.argsort(np.argsort(first_seen))
    chain[in_chain] = rank[new]
    return chain


def force_chains(
    contacts: xr.Dataset,
    *,
    particles: xr.Dataset | None = None,
    angle: float = 45.0,
    min_particles: int = 3,
) -> xr.DataArray:
    """Force-chain id of every contact (Peters et al. 2005); -1 for contacts in no chain.

    Parameters
    ----------
    contacts : xarray.Dataset
        A contacts Dataset with ``force`` on particle ``i`` (e.g. from
        :func:`granxr.open_contacts` of a ``compute pair/gran/local`` dump),
        and ``normal``/``distance`` or ``position_i``/``position_j``.
    particles : xarray.Dataset, optional
        Particles Dataset with ``radius`` (frames matching the contacts'
        ``frame``) for the contact points and particle volumes.
    angle : float
        Largest angle, in degrees, between a link's branch vector and the major
        principal stress direction of both its particles.
    min_particles : int
        Fewest particles in a chain.

    Returns
    -------
    xarray.DataArray
        ``chain(contact)`` int64, numbered 0, 1, ... within each frame (ids are
        not tracked across frames), with the contacts' coordinates.

    Examples
    --------
    >>> import numpy as np, xarray as xr
    >>> c = xr.Dataset({  # two contacts at right angles: no straight chain
    ...     "i": ("contact", [1, 2]), "j": ("contact", [2, 3]),
    ...     "normal": (("contact", "spatial"), [[0.0, 0, 1], [1.0, 0, 0]]),
    ...     "distance": ("contact", [1.0, 1.0]),
    ...     "force": (("contact", "spatial"), [[0.0, 0, -1], [-1.0, 0, 0]])})
    >>> force_chains(c).values.tolist()
    [-1, -1]
    """
    if not 0 < angle <= 90:
        raise ValueError(f"angle must be in (0, 90] degrees, got {angle!r}")
    if min_particles < 2:
        raise ValueError(f"min_particles must be >= 2, got {min_particles!r}")
    chain = np.full(contacts.sizes["contact"], -1, dtype=np.int64)
    if "frame" in contacts.coords and contacts["frame"].dims == ("contact",):
        frame = contacts["frame"].values
        for f in np.unique(frame):
            rows = np.flatnonzero(frame == f)
            chain[rows] = _frame_chains(
                contacts.isel(contact=rows), particles, angle, min_particles
            )
    else:
        chain[:] = _frame_chains(contacts, particles, angle, min_particles)
    out = xr.DataArray(chain, dims="contact", coords=contacts["i"].coords, name="chain")
    out.attrs = {
        "long_name": "force-chain id (-1: none)",
        "comment": f"Peters et al. 2005 criterion, angle {angle} deg, >= {min_particles} particles",
    }
    return out
