"""A tiny real heap for calibrating friction on LIGGGHTS: the validation test, the real-scene
benchmark and the calibration notebook share it.

:func:`heap_scene` pours 180 soft glass grains (1.5 mm radius, rolling friction 0.3) from a
cylinder onto a floor inside a 8 cm box and lets them rest; one run takes about a second of
one core. Its angle of repose (``observables.angle_of_repose(center=(0.0, 0.0))``) grows
with sliding friction from about 1.5 degrees at 0.05 to about 10 at 0.4 and saturates above
(about 12 at 1.0), with a spread of 1-3 degrees across seeds: a heap this small tells low
frictions apart well and high ones poorly (``docs/calibration.md``).

Examples
--------
>>> scene = heap_scene()
>>> scene.species[0].material.friction, scene.insertion.count, scene.total_steps
(0.5, 180, 20000)
"""

from __future__ import annotations

from typing import Any

from granxr.simulation.scene import Scene

__all__ = ["heap_scene", "HEAP_CENTER"]

#: the heap's axis (x, y): where ``observables.angle_of_repose(center=...)`` measures from
HEAP_CENTER = (0.0, 0.0)


def heap_scene(**changes: Any) -> Scene:
    """The tiny heap: 180 glass grains poured onto a floor, then at rest (20 000 steps).

    Parameters
    ----------
    **changes
        Scene fields to replace (as :meth:`Scene.replace`), e.g. ``seed=3``.

    Returns
    -------
    Scene
        Soft glass (Young's modulus 5 MPa, restitution 0.3, sliding friction 0.5, rolling
        friction 0.3, Hertz contact with the ``cdt`` rolling model), radius 1.5 mm, poured
        at 2500 grains/s from a cylinder (radius 12 mm, z 30-48 mm) for 10 000 steps, then
        10 000 steps at rest; one particles frame at the end. Side walls at +-40 mm.

    Examples
    --------
    >>> scene = heap_scene(seed=3)
    >>> scene.seed, scene.stages[-1].name, scene.dt
    (3, 'rest', 1e-05)
    >>> "rolling_friction" in scene.to_deck()
    True
    """
    from granxr import params
    from granxr.simulation.scene import (
        Box,
        Constant,
        Contact,
        Cylinder,
        Insertion,
        Output,
        Species,
        Stage,
        Wall,
    )

    grains = params.glass.replace(youngs_modulus=5e6, restitution=0.3, rolling_friction=0.3)
    scene = Scene(
        name="heap",
        domain=Box((-0.04, -0.04, 0.0), (0.04, 0.04, 0.05)),
        species=(Species("grain", grains, Constant(0.0015)),),
        insertion=Insertion("rate", region=Cylinder.from_bounds("z", HEAP_CENTER, 0.012, 0.03,
                                                                0.048),
                            count=180, rate=2500, velocity=(0, 0, -0.1)),
        walls=(Wall("plane", "z", position=0.0),
               *(Wall("plane", a, position=p) for a in "xy" for p in (-0.04, 0.04))),
        contact=Contact("hertz", rolling="cdt"),
        stages=(Stage("insert", 10000, name="pour"),
                Stage("settle", 10000, name="rest", outputs=(Output("particles", 10000),))),
        dt=1e-5, seed=1, thermo_every=5000,
    )  # fmt: skip
    return scene.replace(**changes) if changes else scene
