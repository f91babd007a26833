"""Skip what a scene doesn't need, measured: LIGGGHTS cost of unused features, and partial reads.

* LIGGGHTS: time per particle-step (LIGGGHTS' own ``Loop time`` of the measured stage, so
  process start-up, insertion and deck parsing are left out) of the minimal deck granxr
  writes for a scene (``Scene.to_deck``: Hertz without tangential history, no cohesion, no
  rolling friction, no extra computes, one dump at the end) against the same scene with the
  features it does not use switched on, one at a time and all together: tangential history,
  rolling friction (``cdt`` with coefficient 0), cohesion (``sjkr`` with energy density 0),
  extra per-atom computes evaluated every step (``ke/atom``, ``contact/atom``,
  ``stress/atom`` reduced by ``fix ave/time 1 1 1``), and a particle dump every step. Two
  particle counts, 1 and 2 MPI ranks (``mpirun -np 2 --oversubscribe``, as
  :func:`granxr.simulation.runner.liggghts_command` calls it). Each run is a fresh LIGGGHTS
  process; the variants are interleaved within each repeat, so the load of other jobs spreads
  over all of them. The scene is a dense granular gas (periodic box, no gravity, volume
  fraction 0.25, velocities uniform in +-0.5 m/s per component): every grain collides, but
  there are fewer contacts per grain than in a settled packing, so contact-model features
  cost less here than they would there.
* Reading: fresh Python processes timing ``open_trajectory(path, columns=[4 of 15]).load()``
  and ``open_trajectory(path).isel(frame=k).load()`` (one frame of many) against the full
  ``open_trajectory(path).load()`` of a real LIGGGHTS dump (the every-step dump of the
  largest run, index sidecar warm), with the import-only process as a baseline; ratios both
  of the whole process and of the time above the import.

Usage::

    nice -n 5 python benchmarks/bench_skip.py [--repeat 3] [--update-readme]
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import sys
import tempfile
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _harness  # noqa: E402  (the benchmarks' shared timing and README helpers)

COUNTS = (500, 4000)
RANKS = (1, 2)
PARTICLE_STEPS = 1_000_000  # steps of the measured stage = PARTICLE_STEPS / particles
VOLUME_FRACTION = 0.25
RADIUS = 1e-3
FEATURES = ("tangential history", "rolling friction", "cohesion", "extra computes",
            "dump every step")  # fmt: skip
# per-feature variants at every count and rank would double the runs: the largest count
# with one rank gets them, every configuration gets the minimal deck and all features on
PER_FEATURE = ((4000, 1),)
COMPUTES = (
    "compute skip_ke all ke/atom",
    "compute skip_cn all contact/atom",
    "compute skip_st all stress/atom",
    "compute skip_sum all reduce sum c_skip_ke c_skip_cn c_skip_st[1]",
    "fix skip_ave all ave/time 1 1 1 c_skip_sum[1] c_skip_sum[2] c_skip_sum[3]",
)
READ_COLUMNS = ["x", "y", "z", "radius"]


def scene(count: int, features: tuple[str, ...]):
    """The benchmark scene of ``count`` grains with ``features`` (names of FEATURES) on."""
    from granxr import params
    from granxr.simulation.scene import (
        Box,
        Contact,
        Insertion,
        Output,
        Species,
        Stage,
        example_scene,
    )

    unknown = set(features) - set(FEATURES)
    if unknown:
        raise ValueError(f"unknown features {sorted(unknown)}; valid: {FEATURES}")
    half = (count * 4.0 / 3.0 * math.pi * RADIUS**3 / VOLUME_FRACTION) ** (1 / 3) / 2
    box = Box((-half,) * 3, (half,) * 3)
    material = params.glass.replace(youngs_modulus=5e6, rolling_friction=0.0,
                                    cohesion_energy_density=0.0)  # fmt: skip
    contact = Contact(
        "hertz",
        tangential="history" if "tangential history" in features else "no_history",
        rolling="cdt" if "rolling friction" in features else None,
        cohesion="sjkr" if "cohesion" in features else None,
    )
    steps = PARTICLE_STEPS // count
    every = 1 if "dump every step" in features else steps
    measure = Stage(
        "run",
        steps,
        outputs=(Output("particles", every),),
        name="measure",
        extra_commands=COMPUTES if "extra computes" in features else (),
    )
    return example_scene(
        domain=box,
        boundary="p p p",
        walls=(),
        gravity=(0.0, 0.0, 0.0),
        species=(Species("grain", material, RADIUS),),
        insertion=Insertion("pack", region=box, count=count, velocity_spread=(0.5, 0.5, 0.5)),
        contact=contact,
        thermo_every=steps,
        stages=(Stage("insert", 10, name="fill"), measure),
    )


def variants(count: int, ranks: int) -> dict[str, tuple[str, ...]]:
    """Variant label -> features on, for one configuration."""
    out = {"minimal (granxr's deck)": ()}
    if (count, ranks) in PER_FEATURE:
        out.update({f"+ {f}": (f,) for f in FEATURES})
    out["all unused features on"] = FEATURES
    return out


def run_once(count: int, ranks: int, features: tuple[str, ...], root: Path) -> tuple[float, Path]:
    """Seconds per particle-step of the measured stage, and the run directory."""
    from granxr.simulation import read_log, run

    workdir = Path(tempfile.mkdtemp(dir=root))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # pack insertion may place a few grains less
        result = run(scene(count, features), workdir, nprocs=ranks, progress=False)
    if result.status not in ("ok", "short_insertion"):
        raise RuntimeError(f"run in {workdir} failed: {result.status} {result.error}")
    log = read_log(workdir / "log.liggghts")
    loop, steps, atoms = (float(log[k].values[-1]) for k in ("loop_time", "loop_steps",
                                                              "loop_atoms"))  # fmt: skip
    if not (loop > 0 and steps > 0 and atoms > 0):
        raise RuntimeError(f"no loop time for the measured stage in {workdir}/log.liggghts")
    return loop / (steps * atoms), workdir


def bench_liggghts(repeat: int, root: Path) -> tuple[list[str], Path]:
    """Table lines, and an every-step dump of the largest one-rank run for the read side."""
    times: dict[tuple[int, int, str], list[float]] = {}
    dump = None
    for _ in range(repeat):  # interleaved: every variant once per repeat
        for count in COUNTS:
            for ranks in RANKS:
                for label, features in variants(count, ranks).items():
                    per, workdir = run_once(count, ranks, features, root)
                    times.setdefault((count, ranks, label), []).append(per)
                    keep = count == max(COUNTS) and ranks == 1 and features == FEATURES
                    if keep and dump is None:
                        dump = root / "read.dump"
                        shutil.copy(workdir / "post" / "particles_measure.dump", dump)
                    shutil.rmtree(workdir)
    lines = [
        "| particles | MPI ranks | deck | µs per particle-step, median (min-max) | × minimal |",
        "|---|---|---|---|---|",
    ]
    for count in COUNTS:
        for ranks in RANKS:
            base = _harness.spread(times[(count, ranks, "minimal (granxr's deck)")]).median
            for label in variants(count, ranks):
                t = _harness.spread(times[(count, ranks, label)])
                cell = f"{t.median * 1e6:.3f} ({t.low * 1e6:.3f}-{t.high * 1e6:.3f})"
                lines.append(f"| {count} | {ranks} | {label} | {cell} | "
                             f"{t.median / base:.2f} |")  # fmt: skip
    return lines, dump


def bench_read(dump: Path, repeat: int) -> list[str]:
    """Fresh-process reads of ``dump``: all, 4 of its columns, one frame; interleaved."""
    import granxr

    ds = granxr.open_trajectory(str(dump))  # writes the index sidecar once
    frames, particles, names = ds.sizes["frame"], ds.sizes["particle"], list(ds.data_vars)
    per_particle = [n for n in names if "particle" in ds[n].dims]
    ds.close()
    path = repr(str(dump))
    from granxr.io.dump.sidecar import sidecar_path

    sidecar = Path(sidecar_path(dump))
    if not sidecar.exists():
        raise RuntimeError(f"no index sidecar {sidecar} after opening {dump}: the reads below "
                           "would each index the file again")  # fmt: skip
    cases = {
        "import granxr only": "import granxr",
        "open only (index from the sidecar)": f"import granxr\ngranxr.open_trajectory({path})",
        f"all {len(per_particle)} columns, all frames":
            f"import granxr\ngranxr.open_trajectory({path}).load()",
        f"{len(READ_COLUMNS)} of {len(per_particle)} columns ({', '.join(READ_COLUMNS)})":
            f"import granxr\ngranxr.open_trajectory({path}, columns={READ_COLUMNS!r}).load()",
        f"one frame of {frames}":
            f"import granxr\ngranxr.open_trajectory({path}).isel(frame={frames // 2}).load()",
    }  # fmt: skip
    for code in cases.values():  # warm: page cache, numba's cache
        _harness.time_fresh_process(code, repeat=1, warmup=0)
    runs: dict[str, list[float]] = {label: [] for label in cases}
    for _ in range(repeat):
        for label, code in cases.items():
            runs[label].append(_harness.time_fresh_process(code, repeat=1, warmup=0).median)
    stats = {label: _harness.spread(t) for label, t in runs.items()}
    base = stats["import granxr only"].median
    full_label = next(label for label in cases if label.startswith("all "))
    full = stats[full_label].median
    size = dump.stat().st_size / 1e6
    lines = [
        f"Read side: a LIGGGHTS dump of {frames} frames x {particles} grains "
        f"({size:.0f} MB, {len(per_particle)} per-particle columns besides `id`).",
        "",
        "| read (fresh process) | s, median (min-max) | × full read | above import s "
        "| × full read, above import |",
        "|---|---|---|---|---|",
    ]
    for label, t in stats.items():
        cell = f"{t.median:.2f} ({t.low:.2f}-{t.high:.2f})"
        if label == "import granxr only":
            lines.append(f"| {label} | {cell} | {t.median / full:.2f} | 0 | - |")
            continue
        above = t.median - base
        lines.append(f"| {label} | {cell} | {t.median / full:.2f} | {above:.2f} | "
                     f"{above / (full - base):.2f} |")  # fmt: skip
    return lines


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--update-readme", action="store_true")
    args = parser.parse_args(argv)
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        lig, dump = bench_liggghts(args.repeat, root)
        read = bench_read(dump, max(args.repeat, 5))
    load_after = os.getloadavg()
    table = "\n".join([*lig, "", *read])
    print(table)
    if args.update_readme:
        _update_readme(table, args.repeat, load_before, load_after, _commit())
    return 0


def _commit() -> str:
    """The granxr commit measured (``git rev-parse``; "an unknown commit" outside a clone)."""
    import subprocess

    here = Path(__file__).resolve().parents[1]
    out = subprocess.run(["git", "-C", str(here), "rev-parse", "--short", "HEAD"],
                         capture_output=True, text=True)  # fmt: skip
    dirty = subprocess.run(["git", "-C", str(here), "status", "--porcelain", "granxr"],
                           capture_output=True, text=True)  # fmt: skip
    if out.returncode or not out.stdout.strip():
        return "an unknown commit"
    return out.stdout.strip() + (" with local changes" if dirty.stdout.strip() else "")


def _update_readme(table: str, repeat: int, before, after, commit: str) -> None:
    header = "## Skipping unused features"
    load = " / ".join(f"{x:.2f}" for x in before), " / ".join(f"{x:.2f}" for x in after)
    note = (
        f"{header}\n\n"
        f"Medians of {repeat} repeats (reads: of {max(repeat, 5)}), variants interleaved, "
        f"measured while other jobs ran on the machine (2 cores, {os.cpu_count()} logical "
        f"CPUs; load average 1/5/15 min {load[0]} before, {load[1]} after; LIGGGHTS 3.8, "
        f"Python {sys.version.split()[0]}, granxr at {commit}), under `nice -n 5`. A ratio "
        "whose min-max range overlaps the minimal deck's is not distinguishable from 1 here. "
        "Time per particle-step is "
        "LIGGGHTS' `Loop time` of the measured stage over steps x grains: a dense granular "
        f"gas of {' and '.join(map(str, COUNTS))} glass grains (R = 1 mm, E = 5 MPa, periodic "
        f"box, no gravity, volume fraction {VOLUME_FRACTION}, {PARTICLE_STEPS:,} "
        "particle-steps per run). The minimal deck is what `Scene.to_deck` writes for a scene "
        "that uses none of the features; each `+` row switches one on (rolling friction "
        "`cdt` with coefficient 0, cohesion `sjkr` with energy density 0, so the physics is "
        "the same), the last row all of them. A gas has fewer contacts per grain than a "
        "packing, so the contact-model rows understate what they cost in a packing; the "
        "dump row does not depend on it. The 2 ranks share the machine's two cores with the "
        "other jobs' processes.\n\n"
        "```\nnice -n 5 python benchmarks/bench_skip.py --repeat 3 --update-readme\n```\n\n"
        f"{table}\n"
    )
    _harness.update_readme(header, note)


if __name__ == "__main__":
    sys.exit(main())
