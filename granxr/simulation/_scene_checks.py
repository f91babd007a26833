"""Scene-wide checks :class:`~granxr.simulation.scene.Scene` runs on construction: thermo
columns, the computes/fixes/variables output columns name, multisphere clumps, explicit pair
values (``Contact.pairs``, :func:`pair_values`), and heat conduction against species,
insertions, outputs and wall temperatures.

Examples
--------
>>> from granxr.simulation._scene_checks import _defined_ids
>>> sorted(_defined_ids(["compute pe all pe/atom", "variable n equal 2"]))
['c_pe', 'v_n']
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from granxr.errors import SceneError
from granxr.simulation._validate import set_field
from granxr.simulation.parts import HEAT_COLUMNS, Heat, wall_names

if TYPE_CHECKING:
    from granxr.simulation.scene import Scene


def _check_monitoring_and_clumps(scene: Scene) -> None:
    """Scene-wide checks of thermo columns and multisphere clumps."""
    from granxr.simulation._validate import THERMO_KEYWORDS, check_column

    if isinstance(scene.thermo_columns, str):
        raise SceneError("Scene.thermo_columns must be a sequence of column names")
    columns = tuple(check_column(c, "Scene.thermo_columns", THERMO_KEYWORDS)
                    for c in scene.thermo_columns)  # fmt: skip
    if len(set(columns)) != len(columns) or {"step", "atoms", "ke"} & set(columns):
        raise SceneError(
            f"Scene.thermo_columns repeats a column (step atoms ke c_rke are "
            f"always written): {columns}"
        )
    set_field(scene, "thermo_columns", columns)
    if scene.fraction_basis not in ("number", "mass"):
        raise SceneError(
            f"Scene.fraction_basis must be 'number' or 'mass', got {scene.fraction_basis!r}"
        )
    # compute/fix/variable columns must name what the stages' extra commands define: the
    # thermo ones the first stage's (the thermo line follows them), a dump's its stage's or
    # an earlier one's
    defined = {"c_rke"}
    for k, stage in enumerate(scene.stages):
        defined |= _defined_ids(stage.extra_commands)
        named = [*(c for o in stage.outputs for c in o.extra_columns),
                 *(columns if k == 0 else ())]  # fmt: skip
        for column in named:
            if column[:2] in ("c_", "f_", "v_") and column.split("[")[0] not in defined:
                where = "Scene.thermo_columns" if column in columns else "Output.extra_columns"
                raise SceneError(
                    f"{where} {column!r}: no compute, fix or variable "
                    f"{column[2:].split('[')[0]!r} is defined by the extra_commands of stage "
                    f"{scene.stage_names()[k]!r} or before"
                )
    # clumps and plain spheres may mix: fix multisphere moves the bodies, fix nve/sphere the
    # free spheres (the deck writes it first, so multisphere then sets its bodies' spheres)
    clumps = [sp.clump is not None for sp in scene.species]
    outputs = [o for st in scene.stages for o in st.outputs]
    if not any(clumps):
        if any(o.kind == "bodies" for o in outputs):
            raise SceneError("a bodies output needs clump species (Species.clump)")
        if any("mol" in o.columns for o in outputs if o.kind == "particles"):
            raise SceneError("the 'mol' column (body id) needs clump species (Species.clump)")
        if getattr(scene.insertion, "orientation", None) is not None:
            raise SceneError("Insertion.orientation needs clump species (Species.clump)")
    # the explicit pair values (Contact.pairs) against the species, walls and meshes
    pair_values(scene)


def _written_pair_values(contact) -> set[str]:
    """The Material attributes whose ``peratomtypepair`` matrix the deck writes, and the
    ``peratomtypepair`` properties of the contact's models (LIGGGHTS names)."""
    from granxr.simulation._models import required_properties

    written = {"restitution", "friction"}
    written |= {p.name for p in required_properties(contact.model, contact.rolling,
                                                    contact.cohesion)
                if p.style == "peratomtypepair"}  # fmt: skip
    if contact.cohesion:
        written.add("cohesion_energy_density")
    if contact.rolling:
        written.add("rolling_friction")
    if contact.rolling in ("epsd", "epsd2", "epsd3", "luding"):
        written.add("rolling_damping")
    return written


def pair_values(scene: Scene) -> dict[str, dict[tuple[int, int], float]]:
    """``Contact.pairs`` as matrix entries: Material attribute (or, for a Pair's
    ``properties``, the LIGGGHTS property name) -> {(type i, type j): value} (0-based atom
    types, i <= j); checked against the scene's species, walls and meshes.

    Raises
    ------
    SceneError
        For a name that is no species, wall or wall mesh; a wall or mesh of a species' atom
        type (no material, or a species' material: its pair would be that species'); two
        names of one type pair with different values; a value whose matrix the deck does not
        write.

    Examples
    --------
    >>> from granxr.simulation.scene import Contact, example_scene
    >>> from granxr.simulation.parts import Pair
    >>> s = example_scene()
    >>> pair_values(s.replace(contact=Contact(pairs=[Pair("grain", "grain", friction=0.2)])))
    {'friction': {(0, 0): 0.2}}
    """
    pairs = scene.contact.pairs or ()
    if not pairs:
        return {}
    nspecies = len(scene.species)
    types: dict[str, tuple[int, str]] = {sp.name: (k, f"species {sp.name!r}")
                                         for k, sp in enumerate(scene.species)}  # fmt: skip
    parts = [*(("wall", n, w.material) for n, w in zip(wall_names(scene), scene.walls,
                                                        strict=True)),
             *(("mesh", m.name, m.material) for m in scene.meshes if m.wall)]  # fmt: skip
    for kind, name, mat in parts:
        k = scene.type_of(mat) - 1
        if name in types and types[name][0] != k:
            raise SceneError(f"Contact.pairs: {name!r} names parts of different atom types")
        types[name] = (k, f"{kind} {name!r}")
    out: dict[str, dict[tuple[int, int], float]] = {}
    written = _written_pair_values(scene.contact)
    for pair in pairs:
        ends = []
        for name in (pair.a, pair.b):
            if name not in types:
                raise SceneError(f"Contact.pairs: {name!r} is no species, wall or wall mesh of "
                                 f"the scene ({', '.join(types)})")  # fmt: skip
            k, what = types[name]
            if k < nspecies and not what.startswith("species"):
                raise SceneError(
                    f"Contact.pairs: {what} has the atom type of species "
                    f"{scene.species[k].name!r} (no material, or a species' one), so its pair "
                    "values would be that species' too: give it a material no species has"
                )
            ends.append(k)
        key = (min(ends), max(ends))
        for name, value in {**pair.values(), **(pair.properties or {})}.items():
            if name not in written:
                raise SceneError(
                    f"Pair({pair.a!r}, {pair.b!r}).{name}: the deck writes no such matrix for "
                    f"this contact model (rolling values need Contact.rolling, "
                    "cohesion_energy_density Contact.cohesion)"
                )
            table = out.setdefault(name, {})
            if key in table and table[key] != value:
                raise SceneError(
                    f"Contact.pairs gives two {name} values for one pair of atom types "
                    f"({pair.a!r}, {pair.b!r}): {table[key]} and {value}"
                )
            table[key] = value
    return out


def wall_conductivities(scene: Scene) -> dict[int, float]:
    """The thermal conductivities walls and wall meshes give their atom types
    (``Wall``/``Mesh`` ``conductivity``): {0-based atom type: W m-1 K-1}.

    Raises
    ------
    SceneError
        For a part whose material is a species' (its conductivity would be that species'
        too), or two parts of one atom type (one material) that exchange heat with different
        conductivities (one given, one not: the type has only one).

    Examples
    --------
    >>> from granxr import params
    >>> from granxr.simulation.scene import Heat, Wall, example_scene
    >>> floor = Wall("plane", "z", position=0.0, material=params.steel, temperature=400.0,
    ...              conductivity=50.0)
    >>> wall_conductivities(example_scene(walls=(floor,), heat=Heat(1.0, 800.0)))
    {1: 50.0}
    """
    nspecies = len(scene.species)
    parts = [*((f"wall {n!r}", w) for n, w in zip(wall_names(scene), scene.walls, strict=True)),
             *((f"mesh {m.name!r}", m) for m in scene.meshes if m.wall)]  # fmt: skip
    given: dict[int, tuple[str, float | None]] = {}
    out: dict[int, float] = {}
    for what, part in parts:
        if part.temperature is None:
            continue  # adiabatic: its type's conductivity is not used for it
        k = scene.type_of(part.material) - 1
        value = part.conductivity
        if value is not None and k < nspecies:
            raise SceneError(
                f"{what}: its material is species {scene.species[k].name!r}'s, so its "
                "conductivity would be that species' too: give it a material no species has"
            )
        if k >= nspecies and k in given and given[k][1] != value:
            other, v = given[k]
            raise SceneError(
                f"{what} and {other} are one atom type (one material) and exchange heat, so "
                f"they share one conductivity: got {value} and {v} (None: the first "
                "species')"
            )
        given.setdefault(k, (what, value))
        if value is not None:
            out[k] = value
    return out


def _defined_ids(commands) -> set[str]:
    """``c_ID``, ``f_ID``, ``v_NAME`` of the computes, fixes and variables ``commands`` make."""
    prefix = {"compute": "c_", "fix": "f_", "variable": "v_"}
    return {prefix[w[0]] + w[1] for w in (c.split() for c in commands)
            if len(w) > 1 and w[0] in prefix}  # fmt: skip


def _check_heat(scene: Scene) -> None:
    """Scene.heat against the species, the insertion and the heat columns of outputs."""
    if isinstance(scene.heat, dict):
        set_field(scene, "heat", Heat(**scene.heat))
    heat = scene.heat
    columns = {c for st in scene.stages for o in st.outputs for c in o.columns}
    hot = [*(f"wall {n!r}" for n, w in zip(wall_names(scene), scene.walls, strict=True)
             if w.temperature is not None),
           *(f"mesh {m.name!r}" for m in scene.meshes if m.temperature is not None)]  # fmt: skip
    if heat is not None:
        wall_conductivities(scene)
    if heat is None:
        used = sorted(columns & set(HEAT_COLUMNS))
        if used:
            raise SceneError(f"Output columns {used} need Scene.heat (heat conduction)")
        if hot:
            raise SceneError(
                f"the temperature of {', '.join(hot)} needs Scene.heat (heat conduction)"
            )
        return
    if not isinstance(heat, Heat):
        raise SceneError(f"Scene.heat must be a Heat, got {heat!r}")
    clumps = [sp.name for sp in scene.species if sp.clump is not None]
    if clumps:  # LIGGGHTS' fix multisphere documents it (3.8 runs it, with no body heat)
        raise SceneError(
            f"Scene.heat with clump species {clumps}: LIGGGHTS' fix multisphere does not "
            "support heat transfer (each sphere of a body would keep its own temperature)"
        )
    names = [s.name for s in scene.species]
    for name in ("conductivity", "capacity"):
        heat.values(name, names)
    if len(set(heat.values("temperature", names))) > 1 and scene.insertion.kind != "pack":
        raise SceneError(
            "different initial temperatures per species need a 'pack' insertion (the deck "
            "sets them right after it); one temperature for all species works with any "
            f"insertion, got {scene.insertion.kind!r}"
        )
    staged = [n for n, st in zip(scene.stage_names(), scene.stages, strict=True)
              if getattr(st, "insertion", None) is not None]  # fmt: skip
    if len(set(heat.values("temperature", names))) > 1 and staged:
        raise SceneError(
            "different initial temperatures per species are set right after the scene's "
            f"insertion only; the stage insertions of {staged} would insert their grains at "
            "the first species' temperature: give one temperature, or run those stages as "
            "separate scenes"
        )
