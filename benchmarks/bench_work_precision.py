"""Whole-scene work against precision: two real LIGGGHTS scenes at six time steps.

* settling: 300 soft glass grains (r = 1 mm, E = 5 MPa, e = 0.9) poured into a 20 x 20 x 50 mm
  box and left to settle for 0.3 s; observables: packing fraction of the bottom 5 mm, mean
  coordination number and kinetic energy at the end.
* hopper: 400 stearic-acid grains (r = 1.2 / 1.5 mm, E = 5 MPa) streamed into the STL hopper
  of the tests (a silo of r = 20 mm on a cone down to a 6 mm outlet) and discharged onto a
  floor for 0.35 s in all; observables: the mass discharge rate through the outlet plane
  (z = 20 mm) from t = 0.15 s to the end, and the kinetic energy at the end.

Each scene runs at dt = 2.5, 5, 10, 20, 40, 80 us (the same simulated time at every dt) for
``--seeds`` seeds through :func:`granxr.simulation.work_precision`; the error of a run is its
distance from the run at 2.5 us of the same seed. The figures go to
``docs/_static/work-precision-<scene>.png``, the table to ``benchmarks/README.md``.
CPU time is LIGGGHTS' own ``Loop time`` (one process per run, ``--workers`` runs at a time).

Usage::

    nice -n 5 python benchmarks/bench_work_precision.py [--seeds 3] [--workers 2] [--update-readme]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _harness  # noqa: E402  (the benchmarks' shared timing and README helpers)

HERE = Path(__file__).resolve().parent
STATIC = HERE.parent / "docs" / "_static"
MESHES = HERE.parent / "tests" / "data" / "sim"
DTS = [2.5e-6, 5e-6, 1e-5, 2e-5, 4e-5, 8e-5]
HEADER = "## Work against precision (whole scenes)"


def settling_scene(count: int = 300, duration: float = 0.3):
    """Soft glass grains poured into a box and left to settle (frames at 0, T/2, T)."""
    from granxr.regions import Box
    from granxr.simulation.scene import Insertion, Output, Stage, Wall, example_scene

    steps = round(duration / 1e-5)
    return example_scene(
        name="settling",
        domain=Box((-0.01, -0.01, 0.0), (0.01, 0.01, 0.05)),
        walls=(Wall("plane", "z", position=0.0),
               *(Wall("plane", a, position=p) for a in "xy" for p in (-0.01, 0.01))),
        insertion=Insertion("pack", region=Box((-0.009, -0.009, 0.001), (0.009, 0.009, 0.049)),
                            count=count),
        stages=(Stage("insert", steps, name="fill",
                      outputs=(Output("particles", steps // 2),)),),
        dt=1e-5,
        thermo_every=1000,
    )  # fmt: skip


def hopper_scene(count: int = 400, fill: int = 10000, discharge: int = 25000):
    """Stearic-acid grains streamed into the test hopper and discharged onto a floor."""
    from granxr import params
    from granxr.simulation.scene import (
        Cylinder,
        Discrete,
        Insertion,
        Mesh,
        Output,
        Scene,
        Species,
        Stage,
        Wall,
    )

    grains = params.stearic_acid.replace(youngs_modulus=5e6)
    steel = params.steel.replace(youngs_modulus=5e6)
    every = (Output("particles", 1000),)
    return Scene(
        name="hopper",
        domain=Cylinder.from_bounds("z", (0.0, 0.0), 0.021, -0.03, 0.085),
        species=(Species("stearic_acid", grains, Discrete((0.0012, 0.0015), (1, 1))),),
        # insert_every in steps (not extrude_length) so that it scales with the time step
        insertion=Insertion("stream", face="face", count=count, rate=4000, insert_every=2000,
                            velocity=(0.0, 0.0, -0.3)),
        meshes=(Mesh("hopper", str(MESHES / "hopper.stl"), material=steel),
                Mesh("face", str(MESHES / "face.stl"), wall=False)),
        walls=(Wall("plane", "z", position=-0.03, material=steel),
               Wall("cylinder", "z", radius=0.0205, material=steel)),
        stages=(Stage("insert", fill, name="fill", outputs=every),
                Stage("run", discharge, name="discharge", outputs=every)),
        dt=1e-5,
        seed=2019,
        thermo_every=1000,
    )  # fmt: skip


def observables(name: str) -> dict:
    from granxr.regions import Box
    from granxr.simulation import observables as obs

    if name == "settling":
        bottom = Box((-0.01, -0.01, 0.0), (0.01, 0.01, 0.005))
        return {"packing_fraction": obs.packing_fraction(bottom),
                "mean_coordination": obs.mean_coordination(),
                "final_kinetic_energy": obs.final_kinetic_energy()}  # fmt: skip
    # frames every 1000 steps of 10 us: frame 15 is t = 0.15 s
    outlet = ([0.0, 0.0, 0.02], (0.0, 0.0, -1.0))
    return {"discharge_rate": obs.discharge_rate(outlet, start=15),
            "final_kinetic_energy": obs.final_kinetic_energy()}  # fmt: skip


def _g(x: float) -> str:
    return "" if not np.isfinite(x) else f"{x:.3g}"


def table(name: str, wp) -> str:
    names = [n for n in observables(name)]
    head = ["dt (s)", "steps", "steps/contact", "dt/T_R", "runs ok", "CPU s (median)"]
    head += [f"{n} (mean, spread, median error)" for n in names]
    rows = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for k, dt in enumerate(wp.dt.values):
        at = wp.isel(dt=k)
        cells = [f"{dt:g}", str(int(at.steps)), f"{float(at.steps_per_contact):.1f}",
                 f"{float(at.fraction_rayleigh):.3f}",
                 f"{int(at.counted.sum())}/{at.sizes['seed']}",
                 _g(float(at.cpu_time.where(at.counted == 1).median()))]  # fmt: skip
        for n in names:
            cells.append(f"{_g(float(at[f'{n}_mean']))}, {_g(float(at[f'{n}_spread']))}, "
                         f"{_g(float(at[f'{n}_error'].median()))}")  # fmt: skip
        rows.append("| " + " | ".join(cells) + " |")
    notes = [f"- {n}: {wp[f'{n}_order'].attrs['note']}" for n in names]
    return "\n".join(rows) + "\n\n" + "\n".join(notes)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--scenes", nargs="*", default=["settling", "hopper"])
    parser.add_argument("--root", default=str(HERE / "_data" / "work-precision"))
    parser.add_argument("--update-readme", action="store_true")
    args = parser.parse_args(argv)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from granxr.simulation import plot_work_precision, work_precision

    scenes = {"settling": settling_scene, "hopper": hopper_scene}
    sections = []
    load = [os.getloadavg()[0]]
    t_all = time.perf_counter()
    for name in args.scenes:
        t0 = time.perf_counter()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", RuntimeWarning)
            wp = work_precision(scenes[name](), DTS, observables(name),
                                seeds=list(range(1, args.seeds + 1)), workers=args.workers,
                                root=Path(args.root) / name, progress=False)  # fmt: skip
        wall = time.perf_counter() - t0
        load.append(os.getloadavg()[0])
        excluded = [str(w.message) for w in caught if "excluded" in str(w.message)]
        axes = plot_work_precision(wp)
        fig = axes[0].figure
        fig.suptitle(f"{name}: error against LIGGGHTS CPU time, dt = "
                     f"{DTS[0]:g} .. {DTS[-1]:g} s, {args.seeds} seeds")  # fmt: skip
        STATIC.mkdir(parents=True, exist_ok=True)
        fig.savefig(STATIC / f"work-precision-{name}.png", dpi=110, bbox_inches="tight")
        plt.close(fig)
        text = table(name, wp)
        print(f"### {name} ({wall:.0f} s)\n\n{text}\n")
        for e in excluded:
            print(e)
        advice = (f"recommend_timestep (dt=\"auto\", RMS restitution error 1e-3): "
                  f"{wp.attrs['recommend_timestep_dt']:.3g} s; 0.2 T_Rayleigh: "
                  f"{wp.attrs['rayleigh_dt']:.3g} s")  # fmt: skip
        failed = (f"\n\nExcluded runs ({wp.attrs['failed_runs']}):\n\n"
                  + "\n".join(f"- {line.split(' in /')[0]}" for line in
                              wp.attrs["failed"].splitlines())
                  if wp.attrs["failed_runs"] else "")  # fmt: skip
        sections.append(f"### {name}\n\n{advice}; {wall:.0f} s wall for "
                        f"{wp.sizes['dt'] * wp.sizes['seed']} runs.\n\n{text}{failed}")  # fmt: skip
    total = time.perf_counter() - t_all
    if args.update_readme:
        note = (
            f"{HEADER}\n\n"
            "Each scene at six time steps x "
            f"{args.seeds} seeds, every run over the same simulated time "
            "(`granxr.simulation.work_precision`); error = |value - value at dt = 2.5e-06 s| "
            "of the same seed (median over seeds), spread = standard deviation over seeds. "
            f"CPU s = LIGGGHTS' `Loop time` of one process; {args.workers} runs at a time on a "
            f"2-core machine shared with other jobs (1-minute load average {min(load):.1f} to "
            f"{max(load):.1f}), so compare CPU times within one table only. Whole script: "
            f"{total / 60:.1f} min. Figures: `docs/_static/work-precision-*.png` "
            "(see docs/simulation.md).\n\n"
            "```\nnice -n 5 python benchmarks/bench_work_precision.py --seeds "
            f"{args.seeds} --update-readme\n```\n\n" + "\n\n".join(sections) + "\n"
        )
        _harness.update_readme(HEADER, note)
    return 0


if __name__ == "__main__":
    sys.exit(main())
