"""``granxr demo --out demo-output``: the whole granxr loop in under a minute.

It builds a small scene (soft grains poured into a box), runs it with LIGGGHTS,
ingests the run into one NetCDF file and writes three plots: the overlap histogram of
the last frame, the kinetic energy over time and a snapshot of the packing. Without
LIGGGHTS it says so and analyses a real LIGGGHTS run bundled with granxr instead
(the ``packing`` tutorial: 338 grains grown into a dense packing).
"""

from __future__ import annotations

import dataclasses
import shutil
from collections.abc import Callable
from importlib import resources
from pathlib import Path

__all__ = ["DemoResult", "demo_scene", "run_demo", "sample_files"]


@dataclasses.dataclass(frozen=True)
class DemoResult:
    """Where the demo's outputs are."""

    netcdf: Path
    plots: list[Path]
    ran_liggghts: bool


def demo_scene():
    """The demo's scene: 400 soft glass grains poured into a 4 x 4 x 8 cm box.

    Examples
    --------
    >>> demo_scene().insertion.count
    400
    """
    from granxr import params
    from granxr.simulation.scene import (
        Box,
        Constant,
        Discrete,
        Insertion,
        Output,
        Scene,
        Species,
        Stage,
        Wall,
    )  # fmt: skip

    soft = params.glass.replace(youngs_modulus=5e6, restitution=0.5)
    walls = [Wall("plane", "z", position=0.0)]
    walls += [Wall("plane", axis, position=p) for axis in "xy" for p in (-0.02, 0.02)]
    return Scene(
        name="demo",
        domain=Box((-0.02, -0.02, 0.0), (0.02, 0.02, 0.08)),
        species=(
            Species("fine", soft, Constant(0.0012), fraction=0.5),
            Species("coarse", soft, Discrete((0.0016, 0.0018), (1, 1)), fraction=0.5),
        ),
        insertion=Insertion("pack", region=Box((-0.018, -0.018, 0.01), (0.018, 0.018, 0.078)),
                            count=400, velocity=(0.0, 0.0, -0.2)),
        walls=tuple(walls),
        stages=(
            Stage("insert", 15000, name="pour",
                  outputs=(Output("particles", 1000), Output("contacts", 5000))),
            Stage("settle", 15000, name="settle",
                  outputs=(Output("particles", 1000), Output("contacts", 5000))),
        ),
        dt=1e-5,
        seed=2019,
        thermo_every=500,
    )  # fmt: skip


def sample_files() -> dict[str, Path]:
    """The bundled real LIGGGHTS sample (dump, log and deck of the packing tutorial).

    Examples
    --------
    >>> sorted(p.name for p in sample_files().values())
    ['dump.packing', 'in.packing', 'log.liggghts']
    """
    base = Path(str(resources.files("granxr") / "data" / "packing"))
    return {"particles": base / "dump.packing", "log": base / "log.liggghts",
            "deck": base / "in.packing"}  # fmt: skip


def _kinetic_energy(particles, log):
    """(time or step, energy, label): ``ds.gran.kinetic_energy()`` when the dump has
    velocities, else LIGGGHTS' own thermo ``KinEng`` from the log (the bundled sample
    dumps no velocities)."""
    if all(v in particles for v in ("vx", "vy", "vz")):
        ke = particles.gran.kinetic_energy()["total"]
        x = particles["time"].values if "time" in particles.coords else particles.timestep.values
        return x, ke.values, "trajectory (granxr)"
    x = log["time"].values if "time" in log.coords else log["step"].values
    return x, log["KinEng"].values, "thermo KinEng (log; the dump has no velocities)"


def _plots(particles, log, out: Path) -> list[Path]:
    """Overlap histogram, kinetic energy and a snapshot (``granxr.analysis.plot``)."""
    import numpy as np
    from matplotlib.figure import Figure

    from granxr.analysis import plot as gplot

    written = []
    last = particles.isel(frame=[-1])
    overlaps = last.gran.overlaps(progress=False).values
    radius = float(np.nanmean(last.radius.values))
    fig = Figure(figsize=(5, 3.5), layout="constrained")
    ax = fig.add_subplot()
    gplot.histogram(overlaps / radius * 100, bins=40, ax=ax)
    ax.set_xlabel("overlap / mean radius (%)")
    ax.set_ylabel("contacts")
    ax.set_title(f"{len(overlaps)} contacts, step {int(last.timestep.values[-1])}")
    written.append(out / "overlap_histogram.png")
    fig.savefig(written[-1], dpi=120)

    x, ke, label = _kinetic_energy(particles, log)
    fig = Figure(figsize=(5, 3.5), layout="constrained")
    ax = fig.add_subplot()
    positive = ke > 0
    ax.semilogy(x[positive], ke[positive], marker=".")
    ax.set_xlabel("time (s)" if x.dtype.kind == "f" else "step")
    ax.set_ylabel("kinetic energy (J)")
    ax.set_title(label)
    written.append(out / "kinetic_energy.png")
    fig.savefig(written[-1], dpi=120)

    frame = particles.isel(frame=-1)
    fig = Figure(figsize=(6, 3.5), layout="constrained")
    ax = fig.add_subplot()
    gplot.snapshot(frame, axis="y", color="radius", ax=ax)
    ax.set_title(f"snapshot, step {int(frame.timestep.values)} (side view)")
    written.append(out / "snapshot.png")
    fig.savefig(written[-1], dpi=120)
    return written


def run_demo(
    out: str | Path = "demo-output",
    *,
    use_liggghts: bool | None = None,
    report: Callable[[str], None] | None = None,
    progress: bool | None = None,
) -> DemoResult:
    """Run the demo (see the module docstring) and return where its outputs are.

    Parameters
    ----------
    out : path-like
        Output folder (created).
    use_liggghts : bool, optional
        Run LIGGGHTS (default: when it is on ``PATH``); ``False`` analyses the bundled sample.
    report : callable, optional
        Called with each progress message (the ``granxr demo`` command prints them).
    progress : bool, optional
        Progress bar for the LIGGGHTS run.

    Returns
    -------
    DemoResult
        The NetCDF file, the plots, and whether LIGGGHTS ran.

    Examples
    --------
    >>> import tempfile
    >>> result = run_demo(tempfile.mkdtemp(), use_liggghts=False)
    >>> result.ran_liggghts, result.netcdf.name, len(result.plots)
    (False, 'demo.nc', 3)
    """
    import xarray as xr

    from granxr.simulation.ingestion import ingest

    say = report or (lambda message: None)
    out = Path(out).absolute()
    out.mkdir(parents=True, exist_ok=True)
    nc = out / "demo.nc"
    have = shutil.which("liggghts") is not None
    ran = have if use_liggghts is None else bool(use_liggghts)
    if ran:
        from granxr.simulation import run

        scene = demo_scene()
        scene.save(out / "demo.toml")
        grains, steps = scene.insertion.count, scene.total_steps
        say(f"running LIGGGHTS on a {grains}-grain scene ({steps} steps)")
        result = run(scene, out / "run", progress=progress)
        say(f"LIGGGHTS finished in {result.elapsed:.1f} s")
        ingest(result.workdir, nc, overwrite=True)
    else:
        why = "LIGGGHTS not asked for" if have else "LIGGGHTS is not installed (not on PATH)"
        say(f"{why}: analysing the bundled real LIGGGHTS sample (packing tutorial) instead")
        ingest(dict(sample_files()), nc, overwrite=True)
    tree = xr.open_datatree(nc)
    particles, log = tree["particles"].to_dataset(), tree["log"].to_dataset()
    plots = _plots(particles, log, out)
    say(f"NetCDF (particles, contacts, log): {nc}")
    for p in plots:
        say(f"plot: {p}")
    say(f"open it with: xarray.open_datatree({str(nc)!r})")
    return DemoResult(netcdf=nc, plots=plots, ran_liggghts=ran)
