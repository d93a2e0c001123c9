"""One command for everything: ``warpgran run | plot | snapshot | bench | pareto | stability | info``.

    warpgran run [CONFIG] [--out R.h5] [--set KEY=VALUE]...   # the ensemble (also: python -m warpgran.ensemble)
    warpgran plot R.h5 [R2.h5 ...] [--out DIR]                # every figure the result files support
    warpgran snapshot [R.h5 | CONFIG | F.gsd] [--movie]       # a realisation drawn to PNG, or a GIF
    warpgran bench | pareto | stability [OPTIONS]             # speed and accuracy tools
    warpgran info [CONFIG]                                    # the resolved config with units and ranges

``warpgran CONFIG ...`` (no command word) still runs the ensemble, as it did before there were
commands. Conventions shared by every command: ``--help`` shows each option's default; a list
is space-separated values after its option (``--batches 1 16 128``; the older comma form
``1,16,128`` is still read); a mistake is one line on stderr and exit code 2; ``--set`` takes
dotted ``section.key=value`` overrides with TOML values (``--set 'trajectory.realisations=[0, 1]'``).
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Sequence

from ..ensemble.arguments import EXIT_USAGE, parser, quiet_warp, version_text


# ------------------------------------------------------------------ info

def info_text(cfg) -> str:
    """The resolved config as TOML, each key followed by a comment with its unit, allowed
    range and meaning (from the field metadata of :mod:`warpgran.config`)."""
    from ..config.sections import SECTIONS, field_info
    from ..config.toml import toml_value as _toml_value

    lines = ["# warpgran config: value  # [unit] allowed range; meaning (units: docs/model.md)"]
    d = cfg.to_dict()
    for sec in SECTIONS:
        lines.append(f"\n[{sec}]")
        for key, value in d[sec].items():
            i = field_info(f"{sec}.{key}")
            unit = f"[{i['unit']}] " if i["unit"] else ""
            lines.append(f"{key} = {_toml_value(value)}  # {unit}{i['range']}; {i['doc']}")
    return "\n".join(lines + results_lines()) + "\n"


def results_lines() -> list[str]:
    """``warpgran info``'s list of results, as TOML comments: every record of
    :data:`warpgran.measure.schema.RESULTS` with its reduction, shape per point and columns with
    their units (which of them a run writes depends on ``inclusions.mode`` and
    ``measure.profiles``, ``jumps``, ``order``; docs/output.md)."""
    from ..measure.schema import RESULTS

    lines = ["", "# results a run can write (which: inclusions.mode, measure.profiles/jumps/order; docs/output.md)",
             "# name: reduction, type and shape per point (R realisations); columns [H5MD unit]"]
    for r in RESULTS.values():
        columns = r.columns_text()
        lines.append(f"# {r.name}: {r.reduction}, {r.dtype} {r.shape_text()}" + (f"; {columns}" if columns else ""))
    return lines


def _info(argv, prog) -> int:
    from ..config.sections import ConfigError

    ap = parser(prog, "Print the resolved config of CONFIG (default: the embedded default ensemble), every key "
                      "with its unit, allowed range and meaning. With a [sweep], the first point's config "
                      "(or --point P's).")
    ap.add_argument("config", nargs="?", help="a config or ensemble TOML")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override (repeatable)")
    ap.add_argument("--point", type=int, default=0, help="sweep point to show")
    a = ap.parse_args(argv)
    from ..ensemble.paths import InputFileError, check_index, check_result, check_source

    try:
        from .snapshot import point_config

        if a.config is not None and check_source(a.config, "CONFIG", ("config", "result")) == "result":
            check_index("--point", a.point, check_result(a.config), "the result (sweep points)")
        sys.stdout.write(info_text(point_config(a.config, a.point, a.set)))
    except (ConfigError, InputFileError) as e:
        sys.stderr.write(f"{prog}: error: {e}\n")
        return EXIT_USAGE
    return 0


# ------------------------------------------------------------------ plot

def plot_files(results: Sequence[str | Path], outdir: str | Path | None = None) -> list[Path]:
    """Every figure the result files support: :func:`warpgran.plot.render` of their points (PNG
    and PDF, ``table_teff.csv`` where free and fixed pairs meet) and each file's F(d) figure
    (:func:`warpgran.plot.figure`) where its sweep has ``inclusions.d``. ``outdir`` defaults
    to ``<first result without .h5>_figures/``. Returns the paths written."""
    from . import plot

    results = [Path(r) for r in results]
    outdir = Path(outdir) if outdir else results[0].with_name(results[0].stem + "_figures")
    written = list(plot.render(plot.read_records(*results), outdir))
    for r in results:
        p = plot.figure(r, outdir / f"{r.stem}_forces.png")
        if p:
            written.append(p)
    return written


def _plot(argv, prog) -> int:
    ap = parser(prog, "Render every figure that result files of `warpgran run` support.")
    ap.add_argument("results", nargs="+", metavar="RESULT.h5", help="result files (rendered together)")
    ap.add_argument("--out", metavar="DIR", help="output directory (default: <first result>_figures/)")
    a = ap.parse_args(argv)
    from ..ensemble.output_files import OutputPathError
    from ..ensemble.paths import InputFileError, check_output_dir, check_result
    from ..ensemble.paths import check_outputs_in
    from .plot import figure_names

    try:  # every input and the folder's files this plot may replace, before any figure
        for r in a.results:
            check_result(r, "RESULT.h5")
        first = Path(a.results[0])
        outdir = check_output_dir(first.with_name(first.stem + "_figures") if a.out is None else a.out)
        check_outputs_in(outdir, figure_names([Path(r).stem for r in a.results]))
        written = plot_files(a.results, outdir)  # a profile figure's file is checked as it is written
    except (InputFileError, OutputPathError) as e:
        sys.stderr.write(f"{prog}: error: {e}\n")
        return EXIT_USAGE
    except (KeyError, OSError) as e:  # HDF5 damaged inside (the opening checks passed): one line, not a traceback
        msg = str(e).strip("'\"").splitlines()[0] if str(e) else e.__class__.__name__
        sys.stderr.write(f"{prog}: error: a result cannot be read (damaged inside: {msg}); figures written so far "
                         f"stay in {outdir}\n")
        return EXIT_USAGE
    for p in written:
        print(p)
    if not written:
        print(f"{prog}: no figure: the files hold no observable a figure is made of", file=sys.stderr)
    return 0


# ------------------------------------------------------------------ snapshot

def _snapshot(argv, prog) -> int:
    from . import snapshot
    from ..config.sections import ConfigError

    ap = parser(prog, "Draw one realisation to scale (grains grey, intruders orange, tray phase in the title) "
                      "as a PNG, or with --movie a GIF of a few tray cycles. SOURCE: a result file (the "
                      "realisation is recomputed from its stored config), an ensemble config (TOML), or a GSD "
                      "file of [trajectory]; default: the embedded default ensemble.")
    ap.add_argument("source", nargs="?", help="RESULT.h5, CONFIG.toml or FRAMES.gsd")
    ap.add_argument("--point", type=int, default=0, help="sweep point")
    ap.add_argument("--realisation", type=int, default=0, help="realisation index")
    ap.add_argument("--cycles", type=int, default=None,
                    help="tray cycles to run before drawing (default: the run's transient + measured cycles)")
    ap.add_argument("--frame", type=int, default=-1, help="frame of a GSD source (-1: the last)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="config override (repeatable)")
    ap.add_argument("--device", default="cpu", help="warp device for the recomputation")
    ap.add_argument("--movie", action="store_true", help="write a GIF of --movie-cycles more cycles instead")
    ap.add_argument("--movie-cycles", type=int, default=2, help="tray cycles in the GIF")
    ap.add_argument("--frames-per-cycle", type=int, default=16, help="GIF frames per tray cycle")
    ap.add_argument("--fps", type=int, default=8, help="GIF frames per second")
    ap.add_argument("--out", help="output file (default: <source>.r<realisation>.png or .gif beside it, "
                                  "snapshot.png / movie.gif without a source)")
    ap.add_argument("--verbose", action="store_true", help="Warp's start-up and module messages")
    a = ap.parse_args(argv)
    quiet_warp(a.verbose)  # as warpgran run: no start-up and module-load lines on stdout
    from ..ensemble.output_files import OutputPathError
    from ..ensemble.paths import InputFileError, check_output
    from .snapshot import snapshot_checks

    try:
        out, kind = snapshot_checks(a)
        if kind == "trajectory":
            path = snapshot.save_png(snapshot.picture_from_gsd(a.source, a.frame), out)
        else:
            cfg = snapshot.point_config(a.source, a.point, a.set)
            snapshot.check_realisation_and_cycles(cfg, a)
            sim = snapshot.simulate(cfg, a.realisation, a.cycles, device=a.device)
            label = f"point {a.point}, realisation {a.realisation}"
            # the output checked again after the computation: a file put there meanwhile is not replaced
            check_output(out, "gif" if a.movie else "png", protect=[a.source] if a.source else [])
            if a.movie:
                path = snapshot.save_movie(sim, out, a.movie_cycles, a.frames_per_cycle, a.fps, label=label)
            else:
                path = snapshot.save_png(snapshot.picture_of(sim, 0, label), out)
    except (ConfigError, InputFileError, OutputPathError) as e:
        sys.stderr.write(f"{prog}: error: {e}\n")
        return EXIT_USAGE
    print(path)
    return 0


# ------------------------------------------------------------------ dispatch

def _run(argv, prog) -> int:
    from ..ensemble import run as ensemble

    return ensemble.main(argv, prog=prog, figure=result_figure)


def result_figure(result: str | Path) -> Path | None:
    """The F(d) figure that ``warpgran run`` (and ``python -m warpgran.ensemble``) draws beside
    its result (:func:`warpgran.tools.plot.figure`). matplotlib, optional and slow to import, is
    imported only here, when the figure is drawn."""
    from .plot import figure

    return figure(result)


def _bench(argv, prog) -> int:
    from . import bench

    return bench.main(argv, prog=prog)


def _pareto(argv, prog) -> int:
    from . import pareto

    return pareto.main(argv, prog=prog)


def _stability(argv, prog) -> int:
    from . import stability

    return stability.main(argv, prog=prog)


#: command -> (function(argv, prog) -> exit code, one-line summary)
COMMANDS = {
    "run": (_run, "run an ensemble (sweep x realisations, over MPI ranks) into one HDF5 result file"),
    "plot": (_plot, "render every figure that result files support"),
    "snapshot": (_snapshot, "draw a realisation to scale (PNG), or a few tray cycles (--movie, GIF)"),
    "bench": (_bench, "throughput: particle-steps per second against batch size, scene, precision"),
    "pareto": (_pareto, "run time against error for each integrator, dt and precision"),
    "stability": (_stability, "where an integrator stays stable and accurate in (dt, phi, A0, k)"),
    "info": (_info, "print the resolved config with every key's unit, range and meaning"),
}


def usage() -> str:
    width = max(map(len, COMMANDS))
    lines = ["usage: warpgran COMMAND [OPTIONS]   (warpgran COMMAND --help for its options; "
             "warpgran --version)", "", "commands:"]
    lines += [f"  {name:{width}s}  {summary}" for name, (_, summary) in COMMANDS.items()]
    lines += ["", "warpgran CONFIG [OPTIONS] without a command runs the ensemble (warpgran run)."]
    return "\n".join(lines) + "\n"


def command_name(argv0: str | None = None) -> str:
    """How the command was invoked, for its programs' names: ``python -m warpgran`` where
    ``argv0`` (``sys.argv[0]``) is the package's ``__main__.py``, else ``warpgran``."""
    return "python -m warpgran" if Path(sys.argv[0] if argv0 is None else argv0).name == "__main__.py" else "warpgran"


def main(argv: Sequence[str] | None = None) -> int:
    """``warpgran COMMAND ...``; returns the exit code. Each command's program name (in its
    help and errors) is ``warpgran COMMAND``, or ``python -m warpgran COMMAND`` as invoked so."""
    name = command_name() if argv is None else "warpgran"
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help", "help"):
        sys.stdout.write(usage())
        return 0
    if argv[0] == "--version":
        print(version_text())
        return 0
    if argv[0] in COMMANDS:
        fn, _ = COMMANDS[argv[0]]
        return fn(argv[1:], f"{name} {argv[0]}")
    if argv[0].startswith("-") or argv[0].endswith(".toml"):  # the ensemble's options or config
        return _run(argv, name)
    import difflib

    close = difflib.get_close_matches(argv[0], list(COMMANDS), n=1)
    hint = f" (did you mean '{close[0]}'?)" if close else ""
    sys.stderr.write(f"{name}: error: unknown command {argv[0]!r}{hint}; commands: {', '.join(COMMANDS)}\n")
    return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
