"""Cell data of a mesh averaged over its cells, per frame: :func:`cell_average`.

PyGran's ``Mesh(..., avgCellData=True)`` replaces every cell array of a mesh by
its mean over the cells weighted by the cell volume (hexahedral CFD-DEM grids)
or area (surface meshes). :func:`cell_average` does the same on a mesh Dataset
from :func:`granxr.open_mesh`, for every frame, with the exact cell volumes (PyGran
weighs by each cell's bounding box, which is the same only for axis-aligned boxes).

Examples
--------
>>> import xarray as xr
>>> mesh = xr.Dataset({"volume": ("cell", [1.0, 3.0]),
...                    "voidfraction": (("frame", "cell"), [[0.4, 0.8]])})
>>> round(float(cell_average(mesh)["voidfraction"][0]), 6)
0.7
"""

from __future__ import annotations

from collections.abc import Sequence

import xarray as xr

from granxr.analysis._frames import require_variables

__all__ = ["cell_average"]

_GEOMETRY = ("points", "area", "normal", "volume")


def cell_average(
    mesh: xr.Dataset,
    variables: str | Sequence[str] | None = None,
    *,
    weights: str | None = "auto",
) -> xr.Dataset:
    """Weighted mean of cell data over the cells of a mesh, per frame.

    Parameters
    ----------
    mesh : xarray.Dataset
        Mesh Dataset (:func:`granxr.open_mesh`): triangles or hexahedra.
    variables : str or sequence of str, optional
        The cell variables to average. Default: every floating-point variable with
        a ``cell`` dim that is not geometry (``points``, ``area``, ``normal``,
        ``volume``) and not point data (no ``vertex`` dim).
    weights : str or None
        ``'auto'`` (default): ``volume`` for hexahedra, else ``area`` (PyGran's
        ``avgCellData``); the name of another per-cell variable; ``None``: every cell
        weighs 1.

    Returns
    -------
    xarray.Dataset
        One variable per averaged variable, without the ``cell`` dim
        (``(frame[, spatial])``): ``sum(w v) / sum(w)`` over the cells where ``v``
        is not NaN; ``attrs["weights"]`` names the weights.

    Raises
    ------
    granxr.errors.MissingVariableError
        If a variable or the weights are missing.
    ValueError
        If a variable has no ``cell`` dim.

    Examples
    --------
    >>> import xarray as xr
    >>> mesh = xr.Dataset({"area": ("cell", [1.0, 1.0, 2.0]),
    ...                    "wear": (("frame", "cell"), [[1.0, 2.0, 3.0], [0.0, 0.0, 4.0]])})
    >>> cell_average(mesh)["wear"].values.tolist()
    [2.25, 2.0]
    >>> cell_average(mesh, "wear", weights=None)["wear"].values.round(4).tolist()
    [2.0, 1.3333]
    """
    if weights == "auto":
        weights = "volume" if "volume" in mesh or "area" not in mesh else "area"
    if variables is None:
        names = [
            name
            for name, var in mesh.data_vars.items()
            if "cell" in var.dims
            and "vertex" not in var.dims
            and name not in _GEOMETRY
            and name != weights
            and var.dtype.kind == "f"
        ]
    else:
        names = [variables] if isinstance(variables, str) else list(variables)
    require_variables(mesh, names + ([weights] if weights else []), "cell_average")
    for name in names:
        if "cell" not in mesh[name].dims:
            raise ValueError(f"cell_average: {name!r} has no 'cell' dim (dims {mesh[name].dims})")
    w = mesh[weights] if weights else xr.ones_like(mesh["cell"], dtype=float)
    if weights and "cell" not in w.dims:
        raise ValueError(f"cell_average: the weights {weights!r} have no 'cell' dim")
    out = {}
    for name in names:
        v = mesh[name]
        ww = w.where(v.notnull())
        mean = (v * ww).sum("cell") / ww.sum("cell")
        mean.attrs = {
            k: a for k, a in v.attrs.items() if k in ("units", "long_name", "absent_frames")
        }
        mean.attrs["cell_method"] = f"cell: mean weighted by {weights or 'count'}"
        out[name] = mean
    return xr.Dataset(
        out, attrs={"weights": weights or "none", "source": mesh.attrs.get("source", "")}
    )
