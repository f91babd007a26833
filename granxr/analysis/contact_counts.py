"""Counts of a contact result per frame, empty frames included: :func:`count_per_frame`.

Public home: :mod:`granxr.analysis.neighbors`.

Examples
--------
>>> from granxr.analysis.contact_pairs import contacts
>>> from granxr.testing import make_trajectory
>>> ds = make_trajectory(n_particles=200, n_frames=2, seed=0)
>>> c = contacts(ds)
>>> count_per_frame(c).values.tolist() == c.ncontacts.values.tolist()
True
"""

from __future__ import annotations

import numpy as np
import xarray as xr

__all__ = ["count_per_frame"]


def count_per_frame(contacts: xr.Dataset | xr.DataArray, frames=None) -> xr.DataArray:
    """Contacts per frame on the trajectory's ``frame`` dimension, frames without any included.

    ``contacts.groupby("frame")`` only has the frames that have contacts;
    this count has every frame of the trajectory, with 0 where there are
    none, so it aligns with per-particle results such as
    ``coordination().mean("particle")``.

    Parameters
    ----------
    contacts : xarray.Dataset or xarray.DataArray
        A contact result with a ``frame(contact)`` coordinate:
        :func:`contacts`, :func:`overlaps`, :func:`wall_contacts`, or a
        contacts Dataset from :func:`granxr.open_contacts` (its ``step``
        dimension has every frame), or a selection of their rows.
    frames : xarray.Dataset or array-like, optional
        The frames to count on: a particles Dataset (its ``frame`` coordinate
        and ``timestep``) or the frame labels. Default: the frames recorded in
        ``contacts.attrs["frames"]`` (analysis results), else ``0 ..
        len(step) - 1`` for a contacts Dataset read from a file.

    Returns
    -------
    xarray.DataArray
        ``ncontacts(frame)``, int64.

    Examples
    --------
    >>> from granxr.analysis.neighbors import overlaps
    >>> from granxr.testing import make_trajectory
    >>> ds = make_trajectory(n_particles=200, n_frames=3, seed=0)
    >>> ov = overlaps(ds)
    >>> few = ov.where(ov.frame != 1, drop=True)  # as if frame 1 had no contacts
    >>> count_per_frame(few, ds).values.tolist() == [int((ov.frame == 0).sum()), 0,
    ...                                               int((ov.frame == 2).sum())]
    True
    >>> sorted(int(k) for k in few.groupby("frame").groups)  # groupby drops the empty frame
    [0, 2]
    """
    import pandas as pd

    if "frame" not in contacts.coords or contacts["frame"].dims != ("contact",):
        raise ValueError(
            "count_per_frame needs a contact result with a frame(contact) "
            "coordinate (contacts, overlaps, wall_contacts, open_contacts)"
        )
    timestep = None
    if isinstance(frames, xr.Dataset):
        labels = np.atleast_1d(frames["frame"].values)
        if "timestep" in frames.coords:
            timestep = np.atleast_1d(frames["timestep"].values)
    elif frames is not None:
        labels = np.atleast_1d(np.asarray(frames))
    elif "frames" in contacts.attrs:
        labels = np.atleast_1d(np.asarray(contacts.attrs["frames"]))
    elif "step" in contacts.dims:
        labels = np.arange(contacts.sizes["step"])
    else:
        raise ValueError(
            "count_per_frame: give frames= (the particles Dataset or its frame "
            "labels); this contact result does not record its frames"
        )
    if (
        timestep is None
        and "step" in contacts.coords
        and contacts.sizes.get("step", -1) == len(labels)
    ):
        timestep = contacts["step"].values
    where = pd.Index(labels).get_indexer(np.asarray(contacts["frame"].values))
    if (where < 0).any():
        raise ValueError(
            "count_per_frame: the contacts have frames "
            f"{sorted(set(contacts['frame'].values.tolist()) - set(labels.tolist()))}"
            " that are not among frames="
        )
    counts = np.bincount(where, minlength=len(labels)).astype(np.int64)
    coords = {"frame": labels}
    if timestep is not None:
        coords["timestep"] = ("frame", timestep)
    return xr.DataArray(
        counts,
        dims="frame",
        coords=coords,
        name="ncontacts",
        attrs={"units": "1", "long_name": "contacts per frame"},
    )
