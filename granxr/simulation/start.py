"""Start states: a Scene that begins from particles already there, not from an insertion.

``Scene(..., start=StartState.from_data(path))`` starts from a LIGGGHTS data file
(``atom_style granular``: ``Atoms`` rows ``id type diameter density x y z``, optional
``Velocities`` rows ``id vx vy vz omegax omegay omegaz``); ``StartState.from_dump(dump,
path, frame=-1)`` writes such a file from one frame of a dump (``id``, ``type``, ``x``,
``y``, ``z`` and ``radius`` or ``diameter``; velocities and angular velocities when the
dump has them, zero otherwise; densities from ``mass`` or given) and starts from it. The
deck reads the file with ``read_data`` instead of ``create_box`` (LIGGGHTS 3.8 ``read_dump``
cannot set a granular atom's radius or density, so a dump frame goes through a data file
too). The timestep starts at 0.

The file must fit the scene (checked when the Scene is built, a
:class:`~granxr.errors.SceneError` naming the file): as many atom types as the scene has
(its species, then wall materials), every atom of a species' type, with that species'
density and a radius inside its distribution's range, and the scene's domain as the box.
A scene with a start state may have no insertion (``insertion=None``, then no ``insert``
stage); with one, its insert stages add particles to those of the file.

Examples
--------
>>> import pathlib, tempfile
>>> from granxr.simulation.scene import example_scene, Stage
>>> path = pathlib.Path(tempfile.mkdtemp()) / "bed.data"
>>> _ = path.write_text(
...     "bed\\n\\n2 atoms\\n1 atom types\\n\\n-0.01 0.01 xlo xhi\\n-0.01 0.01 ylo yhi\\n"
...     "0.0 0.03 zlo zhi\\n\\nAtoms\\n\\n1 1 0.002 2500 0 0 0.001\\n2 1 0.002 2500 0 0 0.004\\n")
>>> start = StartState.from_data(path)
>>> start.natoms, start.ntypes
(2, 1)
>>> scene = example_scene(insertion=None, start=start, stages=(Stage("run", 1000),))
>>> [line for line in scene.to_deck().splitlines() if "read_data" in line] == [
...     f'read_data "{path}"']
True
"""

from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

from granxr.errors import FormatError, SceneError

if TYPE_CHECKING:
    from granxr.simulation.scene import Scene

__all__ = ["StartState", "check_start", "read_data_file", "write_data_file"]

_AXES = ("x", "y", "z")
_SECTIONS = ("Atoms", "Velocities")
# relative tolerances: a dump prints 6 significant digits (%g)
_RADIUS_RTOL = 1e-5
_DENSITY_RTOL = 1e-4
_BOX_RTOL = 1e-6


@dataclasses.dataclass(frozen=True)
class StartState:
    """The particles a Scene starts from: a LIGGGHTS data file (see the module docstring).

    Parameters
    ----------
    path : str or path-like
        The data file (made absolute; it must exist and be a readable granular data file).
    dump, frame : optional
        Where the file came from (:meth:`from_dump`), for the record.

    Raises
    ------
    SceneError
        If the file does not exist.
    granxr.errors.FormatError
        If it is not a granular data file (naming the file and line).

    Examples
    --------
    >>> StartState("/no/such.data")
    Traceback (most recent call last):
    ...
    granxr.errors.SceneError: start state: data file '/no/such.data' does not exist
    """

    path: str
    dump: str | None = None
    frame: int | None = None

    def __post_init__(self) -> None:
        from granxr.simulation._validate import check_text

        path = os.path.abspath(os.fspath(self.path))
        check_text(path, "start state data file")
        object.__setattr__(self, "path", path)
        if not os.path.isfile(path):
            raise SceneError(f"start state: data file {path!r} does not exist")
        object.__setattr__(self, "_data", read_data_file(path))

    @classmethod
    def from_data(cls, path: str | os.PathLike) -> StartState:
        """Start from the LIGGGHTS data file ``path`` (``read_data``).

        Examples
        --------
        >>> StartState.from_data("missing.data")  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        granxr.errors.SceneError: start state: data file '...missing.data' does not exist
        """
        return cls(os.fspath(path))

    @classmethod
    def from_dump(
        cls,
        dump: str | os.PathLike,
        path: str | os.PathLike,
        *,
        frame: int = -1,
        ntypes: int | None = None,
        density: float | dict[int, float] | None = None,
    ) -> StartState:
        """Start from frame ``frame`` of the dump ``dump``, written as the data file ``path``.

        Parameters
        ----------
        dump : path
            A LIGGGHTS dump with ``id``, ``type``, ``x``, ``y``, ``z`` and ``radius`` (or
            ``diameter``); ``vx``, ``vy``, ``vz`` and ``omegax``, ``omegay``, ``omegaz`` are
            used when present (zero otherwise).
        path : path
            The data file to write (replaced, atomically).
        frame : int
            The frame (negative counts from the end).
        ntypes : int, optional
            Atom types the file declares (default: the largest type in the frame); give the
            scene's count when walls have materials of their own.
        density : float or dict, optional
            Particle density (kg m-3), one or per atom type; by default from the dump's
            ``mass`` and radius.

        Raises
        ------
        granxr.errors.FormatError
            If the dump lacks a column it needs, or ``frame`` is out of range (naming the
            dump and frame).

        Examples
        --------
        >>> import pathlib, tempfile
        >>> from granxr.testing import write_dump, make_trajectory
        >>> d = pathlib.Path(tempfile.mkdtemp())
        >>> ds = make_trajectory(n_particles=4, n_frames=2, seed=0)
        >>> _ = write_dump(ds, d / "t.dump", columns=["id", "type", "x", "y", "z"])
        >>> StartState.from_dump(d / "t.dump", d / "t.data")  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        granxr.errors.FormatError: ...t.dump frame 1: a start state needs the column radius ...
        """
        import granxr

        dump = os.path.abspath(os.fspath(dump))
        ds = granxr.open_trajectory(dump)
        n = ds.sizes["frame"]
        if not -n <= frame < n:
            raise FormatError(f"frame {frame} is out of range ({n} frames)", path=dump)
        k = frame % n
        ds = ds.isel(frame=k)
        need = ["type", "x", "y", "z"]
        radius = "radius" if "radius" in ds else "diameter"
        for name in (*need, radius):
            if name not in ds:
                raise FormatError(
                    f"a start state needs the column {name if name != 'diameter' else 'radius'}"
                    " (or diameter), the dump has " + " ".join(map(str, ds.data_vars)),
                    path=dump, frame=k,
                )  # fmt: skip
        if density is None and "mass" not in ds:
            raise FormatError("a start state needs the column mass (or density=...)",
                              path=dump, frame=k)  # fmt: skip
        ds = ds.load()
        present = ds["x"].notnull().values
        values = {name: ds[name].values[present] for name in ds.data_vars
                  if ds[name].dims == ("particle",)}  # fmt: skip
        ids = ds["particle"].values[present]
        d = values[radius] * (2.0 if radius == "radius" else 1.0)
        types = values["type"].astype(int)
        if density is None:
            rho = values["mass"] / (math.pi / 6.0 * d**3)
        elif isinstance(density, dict):
            missing = sorted(set(types.tolist()) - set(density))
            if missing:
                raise SceneError(f"from_dump density has no value for atom type {missing[0]}")
            rho = [float(density[t]) for t in types.tolist()]
        else:
            rho = [float(density)] * len(ids)
        zero = [0.0] * len(ids)
        v = [values.get(c, zero) for c in ("vx", "vy", "vz", "omegax", "omegay", "omegaz")]
        lo, hi = ds["box_lo"].values, ds["box_hi"].values
        title = f"granxr start state from {dump} frame {k} (step {int(ds['timestep'])})"
        write_data_file(path, title, ids, types, d, rho, (values["x"], values["y"],
                        values["z"]), v, lo, hi, ntypes or int(types.max()))  # fmt: skip
        return cls(os.fspath(path), dump=dump, frame=k)

    @property
    def natoms(self) -> int:
        """Atoms in the file."""
        return len(self._data["id"])

    @property
    def ntypes(self) -> int:
        """Atom types the file declares."""
        return self._data["ntypes"]


def write_data_file(path, title, ids, types, diameter, density, xyz, velocities, lo, hi,
                    ntypes) -> Path:  # fmt: skip
    """Write a LIGGGHTS granular data file (floats written exactly, ``repr``).

    Examples
    --------
    >>> import pathlib, tempfile
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "a.data"
    >>> _ = write_data_file(p, "t", [1], [1], [0.002], [2500.0], ([0.0], [0.0], [0.001]),
    ...                     [[0.0]] * 6, (-0.01, -0.01, 0.0), (0.01, 0.01, 0.03), 1)
    >>> read_data_file(p)["diameter"].tolist()
    [0.002]
    """
    from granxr._atomic import write_atomic

    def f(x) -> str:
        return repr(float(x))

    lines = [title, "", f"{len(ids)} atoms", f"{int(ntypes)} atom types", ""]
    lines += [f"{f(a)} {f(b)} {c}lo {c}hi" for a, b, c in zip(lo, hi, _AXES, strict=True)]
    lines += ["", "Atoms", ""]
    x, y, z = xyz
    lines += [f"{int(i)} {int(t)} {f(dd)} {f(r)} {f(a)} {f(b)} {f(c)}" for i, t, dd, r, a, b, c
              in zip(ids, types, diameter, density, x, y, z, strict=True)]  # fmt: skip
    lines += ["", "Velocities", ""]
    lines += [" ".join([str(int(i)), *(f(v[k]) for v in velocities)])
              for k, i in enumerate(ids)]  # fmt: skip
    return write_atomic(path, "\n".join(lines) + "\n")


def read_data_file(path: str | os.PathLike) -> dict[str, Any]:
    """The header and atoms of a LIGGGHTS granular data file: ``ntypes``, ``lo``, ``hi``
    and per atom ``id``, ``type``, ``diameter``, ``density`` (numpy arrays).

    Raises
    ------
    granxr.errors.FormatError
        For a malformed file (naming it and the line).

    Examples
    --------
    >>> import pathlib, tempfile
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "bad.data"
    >>> _ = p.write_text("t\\n\\n1 atoms\\n1 atom types\\n0 1 xlo xhi\\n0 1 ylo yhi\\n"
    ...                  "0 1 zlo zhi\\n\\nAtoms\\n\\n1 1 0.002 2500 0 0\\n")
    >>> read_data_file(p)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    granxr.errors.FormatError: ...bad.data (line 11): an Atoms row of atom_style granular is ...
    """
    import numpy as np

    path = os.fspath(path)
    try:
        with open(path, errors="replace") as fh:
            text = fh.read().splitlines()
    except OSError as exc:
        raise SceneError(f"start state: cannot read data file {path!r}: {exc}") from None
    header: dict[str, Any] = {"lo": [None] * 3, "hi": [None] * 3}
    rows: dict[str, list[tuple[int, list[str]]]] = {s: [] for s in _SECTIONS}
    section = None
    for number, raw in enumerate(text[1:], 2):  # the first line is a title
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        words = line.split()
        if words[0] in _SECTIONS and len(words) == 1:
            section = words[0]
            continue
        if words[0][0].isalpha():
            raise FormatError(f"section {words[0]!r} is not read (only Atoms, Velocities)",
                              path=path, line=number)  # fmt: skip
        if section is not None:
            rows[section].append((number, words))
            continue
        _header_line(header, words, path, number)
    if "natoms" not in header or "ntypes" not in header or None in header["lo"]:
        raise FormatError("the header needs 'N atoms', 'N atom types' and xlo xhi, ylo yhi, "
                          "zlo zhi", path=path)  # fmt: skip
    atoms = rows["Atoms"]
    if len(atoms) != header["natoms"]:
        raise FormatError(f"the header says {header['natoms']} atoms, the Atoms section has "
                          f"{len(atoms)}", path=path)  # fmt: skip
    out = {"ntypes": header["ntypes"], "lo": tuple(header["lo"]), "hi": tuple(header["hi"])}
    cols = {"id": [], "type": [], "diameter": [], "density": []}
    for number, words in atoms:
        if len(words) not in (7, 10):
            raise FormatError("an Atoms row of atom_style granular is 'id type diameter "
                              f"density x y z [ix iy iz]', found {len(words)} values",
                              path=path, line=number)  # fmt: skip
        try:
            values = (int(words[0]), int(words[1]), float(words[2]), float(words[3]))
            [float(w) for w in words[4:7]]
        except ValueError:
            raise FormatError(f"not a number in {line!r}", path=path, line=number) from None
        if not (values[2] > 0 and values[3] > 0 and 1 <= values[1] <= header["ntypes"]):
            raise FormatError("an atom needs diameter > 0, density > 0 and a type from 1 to "
                              f"{header['ntypes']}", path=path, line=number)  # fmt: skip
        for key, value in zip(cols, values, strict=True):
            cols[key].append(value)
    for number, words in rows["Velocities"]:
        if len(words) != 7:
            raise FormatError("a Velocities row of atom_style granular is 'id vx vy vz "
                              f"omegax omegay omegaz', found {len(words)} values",
                              path=path, line=number)  # fmt: skip
    out.update({k: np.asarray(v) for k, v in cols.items()})
    return out


def _header_line(header: dict[str, Any], words: list[str], path: str, number: int) -> None:
    try:
        if words[1:] == ["atoms"]:
            header["natoms"] = int(words[0])
        elif words[1:] == ["atom", "types"]:
            header["ntypes"] = int(words[0])
        elif len(words) == 4 and words[2][0] in "xyz" and words[2][1:] == "lo":
            k = _AXES.index(words[2][0])
            header["lo"][k], header["hi"][k] = float(words[0]), float(words[1])
        else:
            raise FormatError(f"header line {' '.join(words)!r} is not read (a granular data "
                              "file: N atoms, N atom types, the box)", path=path,
                              line=number)  # fmt: skip
    except ValueError:
        raise FormatError(f"not a number in {' '.join(words)!r}", path=path,
                          line=number) from None  # fmt: skip


def _domain_bounds(region) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The box ``create_box`` makes of a scene domain (a cylinder's bounding box)."""
    from granxr.analysis.regions import Box

    if isinstance(region, Box):
        return tuple(map(float, region.lo)), tuple(map(float, region.hi))
    dim, centre, lo, hi = region.axis_bounds()
    k = _AXES.index(dim)
    others = [i for i in range(3) if i != k]
    low, high = [0.0] * 3, [0.0] * 3
    low[k], high[k] = lo, hi
    for i, c in zip(others, centre, strict=True):
        low[i], high[i] = c - region.radius, c + region.radius
    return tuple(low), tuple(high)


def check_start(scene: Scene) -> None:
    """Check ``scene.start`` (a :class:`StartState`, or its TOML table) against the scene.

    Raises
    ------
    SceneError
        If the file does not fit the scene (see the module docstring), the scene has
        clumps, per-species initial temperatures, or no insertion and no start state.

    Examples
    --------
    >>> from granxr.simulation.scene import example_scene
    >>> example_scene(insertion=None)
    Traceback (most recent call last):
    ...
    granxr.errors.SceneError: a Scene needs an insertion, or a start state (Scene.start)
    """
    from granxr.simulation._validate import set_field

    start = scene.start
    if isinstance(start, dict):
        start = StartState(**start)
        set_field(scene, "start", start)
    if start is None:
        if scene.insertion is None:
            raise SceneError("a Scene needs an insertion, or a start state (Scene.start)")
        return
    if not isinstance(start, StartState):
        raise SceneError(f"Scene.start must be a StartState, got {start!r}")
    where = f"start state {start.path}"
    if scene.insertion is None and any(st.kind == "insert" for st in scene.stages):
        raise SceneError(f"{where}: an 'insert' stage needs Scene.insertion")
    if any(getattr(sp, "clump", None) is not None for sp in scene.species):
        raise SceneError(f"{where}: multisphere clumps cannot start from a data file "
                         "(LIGGGHTS reads no body of spheres from it)")  # fmt: skip
    if scene.heat is not None:
        temps = scene.heat.values("temperature", [s.name for s in scene.species])
        if len(set(temps)) > 1:
            raise SceneError(f"{where}: per-species initial temperatures are set after an "
                             "insertion; a start state starts at one temperature")  # fmt: skip
    data = start._data
    ntypes = len(scene.type_materials())
    if data["ntypes"] != ntypes:
        raise SceneError(f"{where} declares {data['ntypes']} atom types, the scene has "
                         f"{ntypes} (its species, then wall materials)")  # fmt: skip
    lo, hi = _domain_bounds(scene.domain)
    for k, axis in enumerate(_AXES):
        size = hi[k] - lo[k]
        if (abs(data["lo"][k] - lo[k]) > _BOX_RTOL * size
                or abs(data["hi"][k] - hi[k]) > _BOX_RTOL * size):  # fmt: skip
            raise SceneError(f"{where}: its box along {axis} is {data['lo'][k]}..{data['hi'][k]}"
                             f", the scene's domain {lo[k]}..{hi[k]}")  # fmt: skip
    import numpy as np

    nspecies = len(scene.species)
    ids, types = data["id"], data["type"]
    beyond = np.flatnonzero(types > nspecies)
    if len(beyond):
        k = beyond[0]
        raise SceneError(f"{where}: atom {ids[k]} has type {types[k]}, which is no species' "
                         f"(the scene has {nspecies} species)")  # fmt: skip
    index = types - 1
    rho = np.asarray([sp.material.density for sp in scene.species])[index]
    lo_r = np.asarray([min(sp.radius.bins()[0]) for sp in scene.species])[index]
    hi_r = np.asarray([max(sp.radius.bins()[0]) for sp in scene.species])[index]
    r = data["diameter"] / 2
    for bad, what in ((np.abs(data["density"] - rho) > _DENSITY_RTOL * rho, "density"),
                      ((r < lo_r * (1 - _RADIUS_RTOL)) | (r > hi_r * (1 + _RADIUS_RTOL)),
                       "radius")):  # fmt: skip
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            sp = scene.species[index[k]]
            value, want = ((data["density"][k], sp.material.density) if what == "density"
                           else (r[k], f"{lo_r[k]}..{hi_r[k]}"))  # fmt: skip
            raise SceneError(f"{where}: atom {ids[k]} (type {types[k]}) has {what} {value}, "
                             f"species {sp.name!r} {want}")  # fmt: skip
