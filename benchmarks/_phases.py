"""How well the contact-onset phase quadrature measures the narrow error bands.

The quadrature itself is the library's rule, :func:`granxr.simulation.contact.phases.
phase_quadrature` (composite Gauss-Legendre panels graded geometrically toward phase 0, 1/2
and 1); ``bench_contact.py`` calls it with a finer grading (``ratio=1.25``) so that the bands
of N up to a few thousand steps per contact are resolved too. The fixed-step restitution
error is not smooth in the onset phase: the predicted-velocity scheme on Hooke errs by about
-0.70/N in the band 1 - phase < ~0.17/N, RK4 on Hooke by about +-0.23/N within ~0.17/N of
phase 1/2. :func:`band_measure_error` says how exactly the rule measures such bands.
"""

from __future__ import annotations

import numpy as np


def band_measure_error(nodes, weights, n_values, width=0.17):
    """Largest relative error of the rule's measure of the bands ``width/N`` (0, 1/2, 1)."""
    worst = 0.0
    for c in width / np.asarray(n_values, float):
        for band in (nodes < c, np.abs(nodes - 0.5) < c / 2, 1 - nodes < c):
            worst = max(worst, abs(weights[band].sum() / c - 1.0))
    return worst
