"""``granxr info`` and ``granxr convert``: look at dumps and turn them into NetCDF.

Examples
--------
>>> import argparse
>>> parser = argparse.ArgumentParser(prog="granxr")
>>> register(parser.add_subparsers(dest="command"))
>>> parser.parse_args(["convert", "a.dump", "b.dump", "out.nc"]).files
['a.dump', 'b.dump']
"""

from __future__ import annotations

import argparse
import os

import numpy as np

from granxr.cli import echo
from granxr.units import SYSTEMS

__all__ = ["register", "info_text"]


def info_text(path) -> str:
    """A short description of a dump (or dump series): frames, atoms, columns, box, timesteps.

    Examples
    --------
    >>> import granxr, tempfile, os
    >>> ds = granxr.testing.make_trajectory(n_particles=4, n_frames=2, seed=0, columns=["x"])
    >>> p = granxr.testing.write_dump(ds, os.path.join(tempfile.mkdtemp(), "a.dump"))
    >>> print(info_text(p).splitlines()[1])
      frames: 2 (timesteps 0 .. 1000)
    """
    from granxr.io.dump.index import expand_paths, index_series
    from granxr.io.sniff import sniff

    first = expand_paths(path)[0][0]
    if sniff(first).kind not in ("dump", "dump-local", "dump-bin"):
        return _dataset_info(path)
    series = index_series(path)
    counts = series.counts
    what = "entries" if series.kind == "ENTRIES" else "atoms"
    lo = series.box[:, :, 0].min(axis=0)
    hi = series.box[:, :, 1].max(axis=0)
    changing = bool(np.ptp(series.box, axis=0).max() > 0) if series.n_frames else False
    lines = [
        f"{os.fspath(path)}" + (f" ({len(series.files)} files)" if len(series.files) > 1 else ""),
        f"  frames: {series.n_frames} (timesteps {int(series.timesteps.min())} .. "
        f"{int(series.timesteps.max())})",
        f"  {what} per frame: min {int(counts.min())}, max {int(counts.max())}",
    ]
    if series.kind == "ATOMS" and len(series.ids):
        lines.append(f"  particles (distinct ids): {len(series.ids)}")
    lines += [
        f"  columns ({len(series.columns)}): {' '.join(series.columns)}",
        f"  box ({series.boundary}{', triclinic' if series.tilt is not None else ''}"
        f"{', changes per frame' if changing else ''}): "
        + "  ".join(f"{a:g} {b:g}" for a, b in zip(lo, hi, strict=True)),
    ]
    return "\n".join(lines)


def _dataset_info(path) -> str:
    """The same summary for VTK, H5MD or NetCDF particle files (through the Dataset)."""
    import granxr

    ds = granxr.open_trajectory(path)
    if "frame" not in ds.dims or "particle" not in ds.dims:  # e.g. an AMBER NetCDF
        dims = ", ".join(f"{k}: {v}" for k, v in ds.sizes.items())
        return f"{os.fspath(path)}\n  dims: {dims}\n  variables: {' '.join(map(str, ds.data_vars))}"
    steps = ds["timestep"].values if "timestep" in ds.coords else np.arange(ds.sizes["frame"])
    counts = (
        ds["natoms"].values if "natoms" in ds.coords else np.full(len(steps), ds.sizes["particle"])
    )
    names = [n for n, v in ds.data_vars.items() if v.dims[:2] == ("frame", "particle")]
    lines = [
        f"{os.fspath(path)} ({ds.attrs.get('format', 'dataset')})",
        f"  frames: {len(steps)} (timesteps {int(steps.min())} .. {int(steps.max())})",
        f"  atoms per frame: min {int(counts.min())}, max {int(counts.max())}",
        f"  variables ({len(names)}): {' '.join(names)}",
    ]
    if "box_lo" in ds and "box_hi" in ds:
        lo, hi = ds.box_lo.values.min(axis=0), ds.box_hi.values.max(axis=0)
        lines.append(
            f"  box ({ds.attrs.get('boundary', '?')}): "
            + "  ".join(f"{a:g} {b:g}" for a, b in zip(lo, hi, strict=True))
        )
    return "\n".join(lines)


def _info(args: argparse.Namespace) -> int:
    for path in args.files:
        echo(info_text(path))
    return 0


def _convert(args: argparse.Namespace) -> int:
    import sys

    from granxr.io.export.netcdf import convert, to_netcdf

    out = args.out
    h5md = out.endswith(".h5md")
    if args.compress and args.convention == "amber" and not h5md:
        echo("granxr: error: --compress is not available with --convention amber "
             "(AMBER files are NetCDF-3)", file=sys.stderr)  # fmt: skip
        return 2
    targets = [out] + ([args.vtk] if args.vtk else [])
    existing = [t for t in targets if os.path.lexists(t)]
    if existing and not args.overwrite:  # before writing any of them
        echo(
            f"granxr: error: {', '.join(existing)} exists; pass --overwrite to replace it",
            file=sys.stderr,
        )
        return 1
    overwrite = bool(args.overwrite)
    files = args.files[0] if len(args.files) == 1 else args.files
    progress = False if args.quiet else None
    if not (args.vtk or h5md or args.convention == "amber"):
        convert(
            files, out, units=args.units, dt=args.dt, progress=progress,
            compression="zlib" if args.compress else None, overwrite=overwrite,
        )  # fmt: skip
        return 0
    import granxr

    ds = granxr.open_trajectory(files, units=args.units, dt=args.dt)
    if args.vtk:
        from granxr.io.vtk.write import to_vtk

        to_vtk(ds, args.vtk, progress=progress, overwrite=overwrite)
    if h5md:
        from granxr.io.export.h5md import to_h5md

        to_h5md(ds, out, progress=progress, overwrite=overwrite,
                compression="gzip" if args.compress else None)  # fmt: skip
    elif args.convention == "amber":
        to_netcdf(ds, out, convention="amber", progress=progress, overwrite=overwrite)
    else:  # CF beside the VTK files: the same writer as convert
        to_netcdf(ds, out, progress=progress, overwrite=overwrite,
                  compression="zlib" if args.compress else None)  # fmt: skip
    return 0


def register(subparsers) -> None:
    """Add the ``info`` and ``convert`` subcommands to the ``granxr`` parser."""
    info = subparsers.add_parser("info", help="frames, atoms per frame, columns and box of dumps")
    info.add_argument("files", nargs="+", metavar="FILE", help="dump file, glob or %%-pattern")
    info.set_defaults(func=_info)

    conv = subparsers.add_parser(
        "convert",
        help="convert dumps to NetCDF (CF or AMBER), H5MD (.h5md) and/or VTK",
        description="Convert LIGGGHTS dumps frame by frame (CF NetCDF streams with constant "
        "memory). The output suffix .h5md writes H5MD.",
    )
    conv.add_argument("files", nargs="+", metavar="FILE", help="dump files (one run)")
    conv.add_argument("out", metavar="OUT", help="output file (.nc, or .h5md)")
    conv.add_argument("--convention", choices=("cf", "amber"), default="cf")
    conv.add_argument("--vtk", metavar="FOLDER", help="also write a .vtu per frame and a .pvd")
    conv.add_argument("--units", choices=tuple(SYSTEMS), default="si")
    conv.add_argument("--dt", type=float, default=None, help="timestep size in seconds")
    conv.add_argument(
        "--compress", action="store_true", help="zlib-compress (CF NetCDF, or gzip for H5MD)"
    )
    conv.add_argument(
        "--overwrite", action="store_true", help="replace output files that exist (else: refuse)"
    )
    conv.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    conv.set_defaults(func=_convert)
