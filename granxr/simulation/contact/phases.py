"""The contact-onset phase: a deterministic quadrature over it, and the errors it measures.

A fixed-step scheme's restitution depends on where in a time step the contact starts (the
onset phase in [0, 1): the first overlap is (1 - phase) v_n dt). The dependence is not
smooth: the predicted-velocity scheme on Hooke has a band 1 - phase < ~0.17/N with an error
of ~-0.70/N, RK4 one of width ~0.34/N around phase 1/2. Random phase samples miss such bands
by luck, so every error over the phase in granxr (tests, :func:`recommend_timestep`'s
steps table, benchmarks) uses this one rule: composite Gauss-Legendre panels graded
geometrically toward phase 0, 1/2 (both sides) and 1.

Examples
--------
>>> phase, weight = onset_phases()
>>> phase.sizes["phase"], round(float(weight.sum()), 12)
(248, 1.0)
"""

from __future__ import annotations

from typing import Any

import numpy as np
import xarray as xr

from granxr.errors import ContactModelError

__all__ = ["phase_quadrature", "onset_phases", "phase_errors"]


def phase_quadrature(
    panels: int = 16, ratio: float = 1.5, smallest: float = 1e-6, nodes: int = 2
) -> tuple[np.ndarray, np.ndarray]:
    """Nodes and weights (sum 1) of a composite Gauss-Legendre rule over the phase [0, 1).

    ``panels`` uniform panels, plus panels graded geometrically (``ratio``, down to width
    ``smallest``) toward 0, 1/2 (both sides) and 1, with ``nodes`` Gauss points per panel.
    The defaults give 248 nodes, exact for cubics, that resolve bands of width c/N at 0, 1/2
    and 1 for c/N >= 1e-5 to within ~10 % of their measure.

    Parameters
    ----------
    panels : int, default 16
    ratio : float, default 1.5
        Growth factor of the graded panels (> 1).
    smallest : float, default 1e-6
        Width of the smallest graded panel (in (0, 1 / (2 panels))).
    nodes : int, default 2
        Gauss-Legendre points per panel.

    Returns
    -------
    (numpy.ndarray, numpy.ndarray)
        Phases in (0, 1), increasing, and their weights.

    Examples
    --------
    >>> phi, w = phase_quadrature()
    >>> len(phi), bool(np.all((phi > 0) & (phi < 1)))
    (248, True)
    >>> round(float((w * phi**3).sum()), 12)  # exact for cubics: 1/4
    0.25
    """
    h = 1.0 / int(panels)
    if not (int(panels) >= 1 and ratio > 1 and 0 < smallest < h / 2 and int(nodes) >= 1):
        raise ContactModelError(
            "phase_quadrature needs panels >= 1, ratio > 1, 0 < smallest < 1/(2 panels) and "
            f"nodes >= 1; got panels={panels!r}, ratio={ratio!r}, smallest={smallest!r}, "
            f"nodes={nodes!r}"
        )
    count = int(np.ceil(np.log(h / 2 / smallest) / np.log(ratio))) + 1
    graded = np.geomspace(smallest, h / 2, count)
    edges = np.unique(
        np.concatenate(
            [np.linspace(0, 1, int(panels) + 1), graded, 0.5 - graded, 0.5 + graded, 1 - graded]
        )
    )
    x, w = np.polynomial.legendre.leggauss(int(nodes))
    lo, hi = edges[:-1, None], edges[1:, None]
    return ((lo + hi) / 2 + (hi - lo) / 2 * x).ravel(), ((hi - lo) / 2 * w).ravel()


def onset_phases(**quadrature: Any) -> tuple[xr.DataArray, xr.DataArray]:
    """The quadrature as DataArrays on dim ``phase``: pass the first as ``collide(phase=...)``.

    Keywords go to :func:`phase_quadrature`.

    Examples
    --------
    >>> from granxr.simulation.contact import Hooke, collide
    >>> phase, weight = onset_phases()
    >>> out = collide(Hooke(restitution=0.5, tangential=None), 1.0, steps_per_contact=20,
    ...               phase=phase)
    >>> err = phase_errors(out.restitution, 0.5, weight)
    >>> bool(err["worst"] >= err["rms"] > 0), bool(err["bias"] < 0)
    (True, True)
    """
    phi, w = phase_quadrature(**quadrature)
    return xr.DataArray(phi, dims="phase"), xr.DataArray(w, dims="phase")


def phase_errors(
    value: xr.DataArray, reference: Any, weights: xr.DataArray, dim: str = "phase"
) -> dict[str, xr.DataArray]:
    """RMS, worst and mean (bias) of ``value - reference`` over the onset phase.

    Parameters
    ----------
    value : DataArray
        An outcome on dim ``dim`` (e.g. ``collide(..., phase=onset_phases()[0]).restitution``).
    reference : float or DataArray
        The exact value (broadcast against ``value``).
    weights : DataArray
        Quadrature weights on ``dim`` (sum 1), from :func:`onset_phases`.
    dim : str, default "phase"

    Returns
    -------
    dict
        ``rms`` (square root of the weighted mean square), ``worst`` (largest absolute error
        over the nodes) and ``bias`` (weighted mean), each reduced over ``dim``.

    Examples
    --------
    >>> w = xr.DataArray([0.25, 0.75], dims="phase")
    >>> err = phase_errors(xr.DataArray([1.0, 3.0], dims="phase"), 2.0, w)
    >>> float(err["rms"]), float(err["worst"]), float(err["bias"])
    (1.0, 1.0, 0.5)
    """
    err = value - reference
    return {
        "rms": np.sqrt((weights * err**2).sum(dim)),
        "worst": abs(err).max(dim),
        "bias": (weights * err).sum(dim),
    }
