"""Neighbour search and contacts: cell lists in O(N) per frame, periodic and triclinic.

Low level
---------
:func:`find_pairs` ``(positions, box, cutoff)`` → ``i, j, distance`` (row
indices with ``i < j``, each pair once, sorted by ``(i, j)``), optionally the
minimum-image vectors ``x_j - x_i``. Works on plain numpy arrays; ``box`` is a
:class:`granxr.analysis.geometry.SimulationBox` (periodic and/or triclinic) or
``None`` for free space. Every pair closer than ``cutoff`` (strictly) is
returned; in periodic dimensions the cutoff may be at most half the box's
perpendicular width (minimum-image convention), so each pair has at most one
image within it. A compiled C kernel is used when it was built at install time
(on ``parse_threads`` threads for large sets); the plain numpy kernel gives
identical pairs.

Dataset level
-------------
:func:`contacts` (the contacts Dataset: dim ``contact``), :func:`overlaps`,
:func:`coordination` (``(frame, particle)``, lazy on dask),
:func:`wall_contacts` (primitive planes), :func:`count_per_frame`.

This module is the public home of these names; the code lives in one module per job:
:mod:`~granxr.analysis.pair_search` (:func:`find_pairs`),
:mod:`~granxr.analysis.contact_pairs` (:func:`contacts`, :func:`overlaps`),
:mod:`~granxr.analysis.coordination_numbers` (:func:`coordination`, :func:`body_coordination`),
:mod:`~granxr.analysis.contact_walls` (:func:`wall_contacts`),
:mod:`~granxr.analysis.contact_counts` (:func:`count_per_frame`),
:mod:`~granxr.analysis.overlap_filter` (:func:`overlap_filter`), with the clump helpers in
``granxr.analysis._bodies``.

Examples
--------
>>> import numpy as np
>>> from granxr.analysis.geometry import SimulationBox
>>> from granxr.analysis.neighbors import find_pairs
>>> pts = np.array([[0.05, 0.5, 0.5], [0.95, 0.5, 0.5], [0.5, 0.5, 0.5]])
>>> box = SimulationBox.from_lohi([0, 0, 0], [1, 1, 1], periodic="pp pp pp")
>>> i, j, d = find_pairs(pts, box, 0.2)
>>> i.tolist(), j.tolist(), d.round(6).tolist()
([0], [1], [0.1])
"""

from __future__ import annotations

from granxr.analysis.contact_counts import count_per_frame
from granxr.analysis.contact_pairs import COINCIDENT_NORMAL as COINCIDENT_NORMAL  # public before
from granxr.analysis.contact_pairs import contacts, overlaps
from granxr.analysis.contact_walls import wall_contacts
from granxr.analysis.coordination_numbers import body_coordination, coordination
from granxr.analysis.overlap_filter import overlap_filter
from granxr.analysis.pair_search import find_pairs

__all__ = [
    "find_pairs",
    "contacts",
    "overlaps",
    "coordination",
    "body_coordination",
    "wall_contacts",
    "count_per_frame",
    "overlap_filter",
]
