"""Deterministic quadrature over the contact-onset phase (a copy of the rule in the tests).

The restitution error of a fixed-step scheme is not smooth in the onset phase: the
predicted-velocity scheme on Hooke errs by about -0.70/N in the band 1 - phase < ~0.17/N, RK4
on Hooke by about +-0.23/N within ~0.17/N of phase 1/2. Random phase samples hit or miss such
bands by luck, so the benchmark integrates over the phase with a composite Gauss-Legendre rule
whose panels are graded geometrically toward 0, 1/2 (both sides) and 1.

This is the rule of ``tests/test_contact_numerics.py`` (``phase_quadrature``), kept here until
it moves into the library; the benchmark uses a finer grading (``ratio``) so that the bands
of N up to a few thousand steps per contact are resolved too.
"""

from __future__ import annotations

import numpy as np


def phase_quadrature(panels=16, ratio=1.5, smallest=1e-6, nodes=2):
    """Nodes and weights (sum 1) of a composite Gauss-Legendre rule over the phase [0, 1).

    ``panels`` uniform panels, plus panels graded geometrically (``ratio``, down to
    ``smallest``) toward 0, 1/2 (both sides) and 1, ``nodes`` Gauss points per panel.
    """
    h = 1.0 / panels
    count = int(np.ceil(np.log(h / 2 / smallest) / np.log(ratio))) + 1
    graded = np.geomspace(smallest, h / 2, count)
    edges = np.unique(
        np.concatenate(
            [np.linspace(0, 1, panels + 1), graded, 0.5 - graded, 0.5 + graded, 1 - graded]
        )
    )
    x, w = np.polynomial.legendre.leggauss(nodes)
    lo, hi = edges[:-1, None], edges[1:, None]
    return ((lo + hi) / 2 + (hi - lo) / 2 * x).ravel(), ((hi - lo) / 2 * w).ravel()


def band_measure_error(nodes, weights, n_values, width=0.17):
    """Largest relative error of the rule's measure of the bands ``width/N`` (0, 1/2, 1)."""
    worst = 0.0
    for c in width / np.asarray(n_values, float):
        for band in (nodes < c, np.abs(nodes - 0.5) < c / 2, 1 - nodes < c):
            worst = max(worst, abs(weights[band].sum() / c - 1.0))
    return worst
