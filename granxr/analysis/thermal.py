"""Temperature of a heat-conducting packing (LIGGGHTS ``fix heat/gran``): mean temperature
over time, for all particles or per atom type (a Scene's species ``i`` is type ``i + 1``).

The per-atom temperature is the dump column ``f_Temp`` (K, see
:data:`granxr.conventions.COLUMNS`). Particles absent from a frame (NaN) are left out of
that frame's mean; a frame without particles (of a type) gives NaN.

Examples
--------
>>> import numpy as np, xarray as xr
>>> ds = xr.Dataset({"f_Temp": (("frame", "particle"), [[300.0, 400.0], [320.0, 380.0]]),
...                  "type": (("frame", "particle"), [[1, 2], [1, 2]])})
>>> mean_temperature(ds).values.tolist()
[350.0, 350.0]
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import xarray as xr

from granxr.analysis import _frames as fr
from granxr.conventions import INT_FILL

__all__ = ["mean_temperature"]


def mean_temperature(
    ds: xr.Dataset,
    *,
    per_type: bool = False,
    species: Sequence[str] | None = None,
    variable: str = "f_Temp",
) -> xr.DataArray:
    """Mean particle temperature per frame, of all particles or per atom type.

    Parameters
    ----------
    ds : xarray.Dataset
        Particles Dataset with the temperature ``variable`` (and ``type`` for
        ``per_type``/``species``).
    per_type : bool
        Give one mean per atom type, along a ``type`` dimension.
    species : sequence of str, optional
        Names of the atom types 1, 2, ... (a Scene's species, in order): implies
        ``per_type`` and labels the ``type`` dimension with a ``species`` coordinate.
    variable : str
        The temperature variable.

    Returns
    -------
    xarray.DataArray
        ``(frame)``, or ``(frame, type)``, with the units of ``variable`` (K for
        ``f_Temp``) and the frame coordinates of ``ds``.

    Raises
    ------
    granxr.errors.MissingVariableError
        When ``ds`` lacks ``variable`` (or ``type`` when needed).
    ValueError
        When ``species`` names fewer types than ``ds`` holds.

    Examples
    --------
    >>> import xarray as xr
    >>> ds = xr.Dataset({"f_Temp": (("frame", "particle"), [[300.0, 400.0, 410.0]]),
    ...                  "type": (("frame", "particle"), [[1, 2, 2]])})
    >>> t = mean_temperature(ds, species=["cold", "hot"])
    >>> t.sel(type=2).values.tolist(), t.species.values.tolist()
    ([405.0], ['cold', 'hot'])
    """
    fr.require_variables(ds, [variable], "mean_temperature")
    temp = ds[variable]
    attrs = {"long_name": "mean particle temperature"}
    if "units" in temp.attrs:
        attrs["units"] = temp.attrs["units"]
    frame_coords = {k: v for k, v in ds.coords.items() if v.dims == ("frame",)}
    if not per_type and species is None:
        out = temp.mean("particle", skipna=True)
        out.attrs = attrs
        return out.rename("mean_temperature").assign_coords(frame_coords)
    fr.require_variables(ds, ["type"], "mean_temperature(per_type=True)")
    kind = ds["type"]
    values = np.unique(np.asarray(kind.values))
    types = [int(t) for t in values if t != INT_FILL and t >= 1]
    if species is not None:
        names = [str(s) for s in species]
        if types and max(types) > len(names):
            raise ValueError(f"mean_temperature: species names {len(names)} types, but the "
                             f"Dataset has type {max(types)}")  # fmt: skip
        types = list(range(1, len(names) + 1))
    means = [temp.where(kind == t).mean("particle", skipna=True) for t in types]
    out = xr.concat(means, dim="type", coords="minimal", compat="override",
                    join="override").assign_coords(type=types)  # fmt: skip
    if species is not None:
        out = out.assign_coords(species=("type", names))
    out = out.transpose("frame", "type") if "frame" in out.dims else out
    out.attrs = attrs
    return out.rename("mean_temperature").assign_coords(frame_coords)
