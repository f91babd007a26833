"""What a LIGGGHTS run's files say about themselves: the log and decks beside them.

Readers are given dump, VTK, mesh or ``dump local`` files; the run's log (found by
content beside them or one folder up) and its ``in.*`` decks say the timestep size
(:func:`timestep_near`) and the ``units`` style (:func:`source_units_near`), and
:func:`in_run_units` labels a freshly read Dataset in the run's units. One rule for
every reader; :mod:`granxr.io.particles` re-exports these names.

Examples
--------
>>> import tempfile
>>> timestep_near([tempfile.mkdtemp() + "/dump.x"]) is None
True
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator, Sequence

import xarray as xr

__all__ = [
    "LOG_SEARCH_FILES",
    "LogSearch",
    "in_run_units",
    "source_units_near",
    "timestep_near",
]


def _logs_near(files: Sequence[str]) -> Iterator[str]:
    """Candidate run logs near ``files``, in the order :func:`timestep_near` describes."""
    from granxr.io.sniff import is_log

    inputs = {os.path.abspath(f) for f in files}
    folder = os.path.dirname(os.path.abspath(files[0]))
    folders = (folder, os.path.dirname(folder))
    for candidate in folders:
        for name in ("log.liggghts", "log.lammps"):
            log = os.path.join(candidate, name)
            if os.path.isfile(log):
                yield log
    for candidate in folders:
        try:
            names = sorted(os.listdir(candidate), key=lambda n: ("log" not in n.lower(), n))
        except OSError:
            continue
        for name in names[:LOG_SEARCH_FILES]:
            path = os.path.join(candidate, name)
            if path in inputs or not os.path.isfile(path) or name in ("log.liggghts", "log.lammps"):
                continue
            if is_log(path):
                yield path


class LogSearch:
    """The run logs near ``files`` (:func:`_logs_near`), searched lazily and once.

    Iterating again replays the logs found so far and goes on where the search stopped, so
    a reader that asks for the timestep and the units reads each candidate file once.

    Examples
    --------
    >>> import tempfile
    >>> logs = LogSearch([tempfile.mkdtemp() + "/dump.x"])
    >>> list(logs), list(logs)
    ([], [])
    """

    def __init__(self, files: Sequence[str]) -> None:
        self._search = _logs_near(files)
        self._found: list[str] = []
        self._done = False

    def __iter__(self) -> Iterator[str]:
        k = 0
        while True:  # each pass yields a found log, finds one more, or ends the search
            if k < len(self._found):
                yield self._found[k]
                k += 1
            elif self._done:
                return
            else:
                try:
                    self._found.append(next(self._search))
                except StopIteration:
                    self._done = True


def timestep_near(files: Sequence[str], *, logs: Iterable[str] | None = None) -> float | None:
    """The timestep size from the run's log beside the files or one folder up.

    ``log.liggghts`` and ``log.lammps`` are looked for first; otherwise the log is found by
    content (:func:`granxr.io.sniff.is_log`) among the other files of those two folders, names
    with ``log`` in them first, at most :data:`LOG_SEARCH_FILES` files per folder, so a run
    logged with ``-log run.txt`` (or its screen saved as ``liggghts.out``) still gives time.
    A log that cannot be read gives no time (None), as a missing one does. The value is in
    the time unit of the run's ``units`` style (:func:`source_units_near`).
    ``logs``: the candidates in that order, when the caller has them (a :class:`LogSearch`
    of ``files``); by default they are searched here.

    Examples
    --------
    >>> import tempfile
    >>> timestep_near([tempfile.mkdtemp() + "/dump.x"]) is None
    True
    """
    from granxr.io.log import timestep_from_log

    for log in _logs_near(files) if logs is None else logs:
        try:
            dt = timestep_from_log(log)
        except Exception:  # a log we cannot read just gives no time
            continue
        if dt:
            return float(dt)
    return None


def source_units_near(
    files: Sequence[str], source_units: str | None = None, *, logs: Iterable[str] | None = None
) -> tuple[str, str]:
    """The LIGGGHTS ``units`` style the files were written in, and where it comes from.

    The run's log (found as for :func:`timestep_near`) echoes the deck's ``units``
    line; without a log that sets one, the input decks (``in.*``) beside the files or
    one folder up are read, when they agree. ``source_units`` (the option of
    :func:`granxr.open_trajectory`) must agree with what they say; without either, the
    files are read as SI. A run in ``units lj`` (LIGGGHTS' reduced units: the deck's
    own numbers) is read as SI with a :class:`granxr.errors.UnitsWarning`, unless
    ``source_units`` names the system of those numbers.

    Parameters
    ----------
    files : sequence of str
        The files read.
    source_units : {"si", "cgs", "micro", "nano"}, optional
        The style the caller says the files are in.
    logs : iterable of str, optional
        The candidate logs in search order (a :class:`LogSearch` of ``files``); by default
        they are searched here.

    Returns
    -------
    style : str
        A key of :data:`granxr.units.LIGGGHTS_UNITS`.
    origin : str
        Where it comes from: ``"log <path> (line <n>)"``, ``"deck <path> (line <n>)"``,
        ``"source_units="``, or ``"assumed: ..."`` (nothing beside the files says).

    Raises
    ------
    granxr.errors.UnitsError
        The log (or deck) says another style than ``source_units``, decks disagree, or
        the run is in a style granxr does not read (``real``, ``metal``, ``electron``).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> run = pathlib.Path(tempfile.mkdtemp())
    >>> _ = (run / "log.liggghts").write_text("LIGGGHTS (Version 3.8.0)\\nunits cgs\\n")
    >>> source_units_near([str(run / "dump.t")])[0]
    'cgs'
    >>> source_units_near([tempfile.mkdtemp() + "/dump.t"], "micro")
    ('micro', 'source_units=')
    """
    import glob

    from granxr.errors import UnitsError, UnitsWarning
    from granxr.io.log import units_from_log
    from granxr.units import LIGGGHTS_UNITS

    said: tuple[str, str] | None = None
    for log in _logs_near(files) if logs is None else logs:
        try:
            found = units_from_log(log)
        except UnitsError:
            raise
        except Exception:  # a log we cannot read says nothing
            continue
        if found is not None:
            said = (found[0], f"log {log} (line {found[1]})")
            break
    if said is None:
        folder = os.path.dirname(os.path.abspath(files[0]))
        decks = {}
        for candidate in (folder, os.path.dirname(folder)):
            for deck in sorted(glob.glob(os.path.join(candidate, "in.*")))[:LOG_SEARCH_FILES]:
                try:
                    found = units_from_log(deck) if os.path.isfile(deck) else None
                except UnitsError:
                    raise
                except Exception:
                    found = None
                if found is not None:
                    decks[deck] = found
        styles = {style for style, _ in decks.values()}
        if len(styles) > 1 and source_units not in styles:
            listed = ", ".join(f"{d}: units {s}" for d, (s, _) in decks.items())
            raise UnitsError(
                f"{files[0]}: the input decks beside it set different unit styles ({listed}); "
                "say which one the files are in with source_units="
            )
        for deck, (style, line) in decks.items():
            if len(styles) == 1 or style == source_units:
                said = (style, f"deck {deck} (line {line})")
                break
    if said is None:
        if source_units is not None:
            return source_units, "source_units="
        return "si", "assumed: no LIGGGHTS log or input deck beside the files sets units"
    style, origin = said
    if source_units is not None:
        if style not in (source_units, "lj"):
            raise UnitsError(
                f"{files[0]}: source_units={source_units!r}, but the run's {origin} says "
                f"'units {style}'; drop source_units= or correct it"
            )
        return source_units, "source_units=" if style == "lj" else origin
    if style == "lj":
        import warnings

        warnings.warn(
            UnitsWarning(
                f"{files[0]}: the run's {origin} says 'units lj' (LIGGGHTS' reduced units: "
                "the deck's own numbers); its values are read as SI. Pass source_units= "
                "(si, cgs, micro, nano) to name the system those numbers are in"
            ),
            stacklevel=4,
        )
        return "si", f"assumed: the run's {origin} says 'units lj'"
    if style not in LIGGGHTS_UNITS:
        raise UnitsError(
            f"{files[0]}: the run's {origin} says 'units {style}'; granxr reads runs in "
            f"{', '.join(sorted(LIGGGHTS_UNITS))} (pass source_units= if the values are in one)"
        )
    return style, origin


def in_run_units(
    ds: xr.Dataset, files: Sequence[str], source_units: str | None = None, units: str | None = "si"
) -> xr.Dataset:
    """A Dataset read from a LIGGGHTS run's files, labelled in the run's units, in ``units``.

    The readers of meshes and contacts build their Dataset with the values as the files
    hold them and ``units`` attributes in SI; the run's system (:func:`source_units_near`,
    the same rule as for particles) relabels them (``m`` becomes ``cm`` for ``units cgs``),
    ``attrs`` get ``units_system``, ``source_units`` and ``source_units_from``, and the
    result is converted to ``units`` (:func:`granxr.units.to_units`; None keeps the run's).

    Parameters
    ----------
    ds : xarray.Dataset
        Fresh from a reader (its attributes are relabelled in place).
    files : sequence of str
        The files read (where the log or deck is looked for).
    source_units : {"si", "cgs", "micro", "nano"}, optional
        The run's ``units`` style, checked against its log (:func:`source_units_near`).
    units : str or None
        The unit system of the result.

    Returns
    -------
    xarray.Dataset

    Raises
    ------
    granxr.errors.UnitsError
        As :func:`source_units_near`.

    Examples
    --------
    >>> import tempfile
    >>> ds = xr.Dataset({"points": ("cell", [2.0], {"units": "m"})})
    >>> files = [tempfile.mkdtemp() + "/wall.vtk"]
    >>> out = in_run_units(ds, files, "cgs")
    >>> out.points.values.tolist(), out.points.attrs["units"], out.attrs["source_units"]
    ([0.02], 'm', 'cgs')
    >>> in_run_units(ds, files, "cgs", units=None).points.attrs["units"]
    'cm'
    """
    from granxr.units import LIGGGHTS_UNITS, conversion, to_units

    style, origin = source_units_near(files, source_units)
    system = LIGGGHTS_UNITS[style]
    if system != "si":
        for variable in ds.variables.values():
            if isinstance(variable.attrs.get("units"), str):
                variable.attrs["units"] = conversion(variable.attrs["units"], system)[1]
    ds.attrs.update(units_system=system, source_units=style, source_units_from=origin)
    if units is not None and units != system:
        ds = to_units(ds, units)
    return ds


#: Files per folder that :func:`timestep_near` sniffs for a log by content (bounded, so a
#: folder of many dump files costs little).
LOG_SEARCH_FILES = 64
