"""``granxr run``, ``granxr sweep`` and ``granxr ingest`` (registered by :mod:`granxr.cli`)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from granxr.cli import echo

__all__ = ["register", "parse_param"]


def parse_param(text: str) -> tuple[str, list[Any]]:
    """Parse ``key=v1,v2,...`` (numbers become int/float, the rest stay strings).

    Examples
    --------
    >>> parse_param("species[0].material.restitution=0.5,0.9")
    ('species[0].material.restitution', [0.5, 0.9])
    >>> parse_param("stages[0].steps=1000,2000")
    ('stages[0].steps', [1000, 2000])
    """
    key, sep, values = text.partition("=")
    if not sep or not key or not values:
        raise argparse.ArgumentTypeError(f"expected key=v1,v2,..., got {text!r}")
    return key.strip(), [_value(v.strip()) for v in values.split(",")]


def _value(text: str) -> Any:
    for convert in (int, float):
        try:
            return convert(text)
        except ValueError:
            pass
    return text


def register(subparsers) -> None:
    """Add the simulation subcommands to the ``granxr`` parser.

    Examples
    --------
    >>> parser = argparse.ArgumentParser()
    >>> register(parser.add_subparsers())
    >>> parser.parse_args(["ingest", "runs/a", "a.nc"]).out
    'a.nc'
    """
    p = subparsers.add_parser("run", help="run a scene (TOML) with LIGGGHTS")
    p.add_argument("scene", help="scene TOML file")
    p.add_argument("--workdir", help="run directory (default: next to the scene, <name>-run)")
    p.add_argument("--np", type=int, default=1, dest="nprocs", help="MPI processes")
    p.add_argument("--timeout", type=float, help="seconds before LIGGGHTS is killed")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_run)

    p = subparsers.add_parser("sweep", help="run a scene for many parameter values")
    p.add_argument("scene", help="scene TOML file")
    p.add_argument("--param", action="append", type=parse_param, required=True,
                   metavar="KEY=V1,V2", help="parameter path and values (repeatable)")  # fmt: skip
    p.add_argument("--mode", choices=("grid", "zip"), default="grid")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--np-per-run", type=int, default=1, dest="nprocs_per_run")
    p.add_argument("--root", default="runs", help="sweep directory (default: runs)")
    p.add_argument("--partition", action="store_true", help="one LIGGGHTS -partition job")
    p.add_argument("--backend", choices=("local", "partition", "slurm"),
                   help="how runs execute (slurm: one job-array task per run, sbatch)")  # fmt: skip
    p.add_argument("--timeout", type=float, help="seconds per run")
    p.add_argument("--no-resume", action="store_true", help="rerun completed runs too")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_sweep)

    p = subparsers.add_parser("ingest", help="a run's (or a sweep's) outputs into one NetCDF file")
    p.add_argument("run_dir", help="run directory, or a sweep root (all its runs, open_sweep)")
    p.add_argument("out", help="NetCDF file to write")
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("--compress", action="store_true", help="zlib compression")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_ingest)


def _run(args) -> int:
    from granxr.simulation import run
    from granxr.simulation.scene import load_scene

    scene_path = Path(args.scene)
    scene = load_scene(scene_path)
    workdir = Path(args.workdir) if args.workdir else scene_path.with_name(f"{scene.name}-run")
    result = run(scene, workdir, nprocs=args.nprocs, timeout=args.timeout,
                 progress=not args.no_progress)  # fmt: skip
    echo(f"run finished in {result.elapsed:.1f} s: {result.workdir}")
    for path in result.files:
        echo(f"  {path.relative_to(result.workdir)}")
    return 0


def _sweep(args) -> int:
    from granxr.simulation import sweep
    from granxr.simulation.scene import load_scene

    scene = load_scene(args.scene)
    params = dict(args.param)
    tree = sweep(scene, params, mode=args.mode, workers=args.workers,
                 nprocs_per_run=args.nprocs_per_run, root=args.root, partition=args.partition,
                 backend=args.backend,
                 timeout=args.timeout, resume=not args.no_resume,
                 progress=not args.no_progress)  # fmt: skip
    ds = tree.ds
    width = max(len(str(n)) for n in ds.name.values)
    for name, status, error in zip(ds.name.values, ds.status.values, ds.error.values, strict=True):
        echo(f"{name:<{width}}  {status:<7} {error}".rstrip())
    # lost_particles / short_insertion runs completed, but are not ok either
    failed = int(sum(s not in ("ok", "cached") for s in ds.status.values))
    echo(f"{ds.sizes['run'] - failed} of {ds.sizes['run']} runs ok under {Path(args.root)}")
    echo(f"results: {Path(args.root) / 'granxr-sweep.nc'} (granxr.simulation.open_sweep)")
    return 1 if failed else 0


def _ingest(args) -> int:
    import sys

    from granxr.simulation.ingestion import ingest
    from granxr.simulation.results import SWEEP_FILE, ingest_sweep

    # a sweep root (it holds the sweep's saved result tree): every run, on parameter dims
    write = ingest_sweep if (Path(args.run_dir) / SWEEP_FILE).is_file() else ingest
    try:
        out = write(args.run_dir, args.out, overwrite=args.overwrite, compress=args.compress,
                    progress=not args.no_progress)  # fmt: skip
    except FileExistsError:
        echo(f"granxr: error: {args.out} exists; pass --overwrite to replace it", file=sys.stderr)
        return 1
    echo(f"wrote {out}")
    return 0
