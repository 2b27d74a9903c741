"""suffem: suffusion in gap-graded soils, from the REV test to finite-element problems.

Subcommands run the paper's REV suffusion test and drained triaxial tests from
small TOML run files, fit erosion laws to data, and show the shipped parameter sets.
Every input is checked before any computation; errors name the field at fault.
"""
from __future__ import annotations

import argparse
import inspect
import logging
import sys
from pathlib import Path

from . import __version__
from .errors import SuffemInputError


# ---------------------------------------------------------------- params
def _params(args) -> int:
    from .parameters import _has_mechanics, available_sets, describe, load_parameter_set

    if args.action == "list":
        for name in available_sets():
            pset = load_parameter_set(name)
            mech = "erosion + mechanics" if _has_mechanics(name) else "erosion"
            print(f"{name:18s} {mech:20s} {pset.title}")
        return 0
    if not args.name:
        raise SuffemInputError("params show: give a set name; allowed: " + ", ".join(available_sets()))
    print(describe(load_parameter_set(args.name)))
    return 0


# ---------------------------------------------------------------- check
def _is_scene(path) -> bool:
    from .config import load_toml

    return "kind" not in load_toml(path)


def _check(args) -> int:
    if _is_scene(args.run_file):
        return _check_scene(args.run_file)
    from .config import read_run_file
    from .parameters import load_parameter_set

    from .cost import check_rev_cost, check_triaxial_cost

    cfg = read_run_file(args.run_file)
    load_parameter_set(cfg["material"]["parameter_set"], cfg["material"]["overrides"])
    {"rev": check_rev_cost, "triaxial": check_triaxial_cost}[cfg["kind"]](cfg)
    print(f"{args.run_file}: ok ({cfg['kind']} run)")
    return 0


def _check_scene(path) -> int:
    """Validate a scene: its keys and values, then its mesh and the groups it names."""
    from mpi4py import MPI

    from .fe.scene_model import build_scene_domain, check_against_mesh
    from .lifecycle import prepare_error_agreement

    prepare_error_agreement()
    scene = _read_scene_on_every_rank(path, MPI.COMM_WORLD)
    estimate = _check_cost(scene, MPI.COMM_WORLD, force=False)  # before meshing: gmsh may not survive it
    if MPI.COMM_WORLD.rank == 0:
        from .cost import describe_estimate

        print(describe_estimate(estimate))
    domain = build_scene_domain(scene, MPI.COMM_WORLD)
    check_against_mesh(scene, domain)
    cells = domain.comm.allreduce(domain.mesh.topology.index_map(domain.tdim).size_local)
    if domain.comm.rank == 0:
        physics = [k for k, on in scene["physics"].items() if on]
        print(f"{path}: ok (scene; {cells} cells; physics: {', '.join(physics)}; "
              f"zones: {', '.join(scene['materials'])}; boundaries: {', '.join(scene['flow']['boundary'])})")
    return 0


# ---------------------------------------------------------------- run
def _read_scene_on_every_rank(path, comm):
    """The scene, read by every rank, which must all have been given the same file."""
    import hashlib

    from .lifecycle import agree, everywhere
    from .scene import read_scene

    scene = agree(comm, read_scene, path)
    digest = hashlib.sha256(Path(path).read_bytes()).hexdigest()
    given = comm.allgather((str(path), digest))
    if len({d for _, d in given}) > 1:
        names = ", ".join(f"rank {rank}: {name}" for rank, (name, _) in enumerate(given))
        raise everywhere(SuffemInputError(f"the ranks were given different scenes ({names}); give every rank the "
                                          f"same file"))
    return scene


def _check_cost(scene, comm, force: bool, directory=None) -> dict:
    """The cost estimate of a scene (suffem.cost), refused when far beyond the machine unless
    forced; rank 0 decides (a .msh file is read once), every rank agrees."""
    from .cost import check_scene_cost
    from .lifecycle import agree

    estimate = agree(comm, lambda: check_scene_cost(scene, force=force, directory=directory, ranks=comm.size)
                     if comm.rank == 0 else None)
    return comm.bcast(estimate, root=0)


def _warnings_and_above(record) -> bool:
    return record.levelno >= logging.WARNING


def _run(args) -> int:
    import functools

    from mpi4py import MPI

    from .fe.scene_run import run_scene
    from .lifecycle import EXIT_SOIL_FAILED, StopSignals, prepare_error_agreement

    comm = MPI.COMM_WORLD
    prepare_error_agreement()
    # the JIT's INFO lines: setuptools puts the root logger back to INFO at every compilation, so
    # a level is not enough; a filter on the root logger stays (added once: the same function)
    logging.getLogger().setLevel(logging.WARNING)
    logging.getLogger().addFilter(_warnings_and_above)
    scene = _read_scene_on_every_rank(args.scene, comm)
    _check_cost(scene, comm, force=args.force, directory=args.out)
    if not args.debug:
        from .fe.compat import silence_hdf5_diagnostics

        silence_hdf5_diagnostics()  # a full disk: suffem's one line, not HDF5's error stack
    stream = functools.partial(print, flush=True)  # a log under a scheduler keeps every line
    with StopSignals(comm, stream=stream) as stop:
        summary = run_scene(scene, comm, out=args.out, stream=stream, restart=args.restart,
                            overwrite=args.overwrite, stop=stop)
    return EXIT_SOIL_FAILED if summary["failure"] and args.fail_on_failure else 0


# ---------------------------------------------------------------- plot
def _plot(args) -> int:
    """history.png from a run's integrals.csv (the figure `suffem run` draws at the end), or with
    --fields pictures of fields from its fields.xdmf (suffem.pictures), or with --list what that holds."""
    csv_path, xdmf_path = _run_outputs(args.run)
    if args.list:
        from .pictures import describe

        print(describe(xdmf_path))
        return 0
    if args.fields is None:
        given = _given(args, _PICTURE_OPTIONS)
        if given:
            raise SuffemInputError(f"plot: {', '.join(given)} only go with --fields (the pictures of fields)")
        return _plot_history(csv_path, args)
    given = _given(args, ("out", "title"))
    if given:
        raise SuffemInputError(f"plot: {', '.join(given)} only go with the history, not with --fields "
                               f"(the pictures go to --out-dir)")
    from .pictures import write_pictures

    out_dir = Path(args.out_dir) if args.out_dir else xdmf_path.parent / "pictures"
    for picture in write_pictures(xdmf_path, args.fields, args.times or "end", out_dir,
                                  size=args.size or (1000, 700), view=args.view or "clip",
                                  common_range=args.common_range, up=args.up or "z"):
        print(f"wrote {picture.path}")
    return 0


# the options of the pictures of fields (default None or False when not given)
_PICTURE_OPTIONS = ("times", "out_dir", "size", "view", "up", "common_range")


def _given(args, options) -> list[str]:
    """The options among ``options`` given on the command line, as typed: ['--out-dir']."""
    return [f"--{k.replace('_', '-')}" for k in options if getattr(args, k) not in (None, False, "")]


def _run_outputs(run: str) -> tuple[Path, Path]:
    """(integrals.csv, fields.xdmf) of a run directory, or of the folder of the file given."""
    path = Path(run)
    if path.is_dir() or not path.suffix:  # a directory, or one that is not there
        return path / "integrals.csv", path / "fields.xdmf"
    if path.suffix == ".xdmf":
        return path.with_name("integrals.csv"), path
    return path, path.with_name("fields.xdmf")


def _plot_history(path: Path, args) -> int:
    from .fe.output import read_integrals_csv
    from .fe.scene_run import history_figure

    if not path.exists():
        raise SuffemInputError(f"plot: {path} does not exist; give a run directory or its integrals.csv")
    try:
        rows, note = read_integrals_csv(path)
    except (ValueError, UnicodeDecodeError) as err:
        raise SuffemInputError(f"plot: {path}: {err}") from None
    if not rows:
        raise SuffemInputError(f"plot: {path} has no complete rows yet (the run wrote none)")
    if note:
        print(f"{path}: {note}")
    out = Path(args.out) if args.out else path.with_name("history.png")
    print(f"wrote {history_figure(rows, out, args.title or path.parent.name)}")
    return 0


def _picture_size(text: str) -> tuple:
    """'1000x700' -> (1000, 700)."""
    width, sep, height = text.lower().partition("x")
    if not (sep and width.isdigit() and height.isdigit()):
        raise argparse.ArgumentTypeError(f"WIDTHxHEIGHT in pixels expected, e.g. 1000x700 (got {text!r})")
    return int(width), int(height)


def _add_plot(sub) -> None:
    """``suffem plot RUN [--fields NAMES --times TIMES ...]``."""
    import textwrap

    from .pictures import known_fields_text

    p = sub.add_parser(
        "plot", help="PNGs of a run: its integrals against time (CSV), or pictures of fields (XDMF)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Without --fields: history.png, the run's integrals against time, from integrals.csv.\n"
                    "With --fields: one PNG per (field, time) from fields.xdmf, drawn offscreen by pyvista\n"
                    "(pip extra suffem[pictures]; tools/run installs it), named FIELD_tSECONDSs.png: a 2D\n"
                    "mesh seen flat, a 3D mesh cut in half through its centre (--view surface: its outside),\n"
                    "a colour bar, and a title with the field, its unit and the time.\n\n"
                    "  suffem plot output/dam_core --fields eroded_fraction,conductivity --times 0,6h,end\n"
                    "  suffem plot output/dam_core --list        # the fields and times the run wrote\n\n"
                    + textwrap.fill("Fields (the file's name, or the alias in parentheses): " + known_fields_text() + ".",
                                    width=88))
    p.add_argument("run", help="the output directory of `suffem run`, or its integrals.csv or fields.xdmf")
    p.add_argument("--out", help="PNG file of the history (default: history.png beside the CSV)")
    p.add_argument("--title", default="", help="title of the history (default: the run directory's name)")
    p.add_argument("--fields", metavar="NAMES",
                   help="comma-separated fields to draw from fields.xdmf instead of the history, or 'all'")
    p.add_argument("--times", metavar="TIMES",
                   help="comma-separated times written in fields.xdmf: seconds, or with a unit s, min, h, d "
                        "(6h, 90min); 'end' the last, 'all' every one (default: end)")
    p.add_argument("--list", action="store_true", help="list the fields and times in fields.xdmf, and stop")
    p.add_argument("--out-dir", metavar="DIR", help="folder of the pictures (default: pictures/ beside fields.xdmf)")
    p.add_argument("--size", type=_picture_size, metavar="WxH", help="picture size in pixels (default: 1000x700)")
    p.add_argument("--view", choices=("clip", "surface"),
                   help="3D meshes: cut in half through the centre (clip, the default) or the outside (surface)")
    p.add_argument("--up", choices=("x", "y", "z"),
                   help="3D meshes: the vertical axis (default: z, as in the cylinder; the 3D dam has y up)")
    p.add_argument("--common-range", action="store_true",
                   help="one colour range per field over the chosen times (default: each picture its min to max)")
    p.set_defaults(handler=_plot)


# ---------------------------------------------------------------- rev
def _rev(args) -> int:
    from .config import read_run_file
    from .runs import run_rev_config, write_rev_outputs

    from .cost import check_rev_cost

    cfg = read_run_file(args.run_file, kind="rev")
    directory = Path(args.out or cfg["output"]["directory"])
    check_rev_cost(cfg, force=args.force, directory=directory)
    result, labels = run_rev_config(cfg)
    files = write_rev_outputs(result, labels, directory, title=cfg["title"],
                              figure=cfg["output"]["figure"] and not args.no_figure)
    for k, label in enumerate(labels):
        failure = (f", FAILED at t = {result.failure_time[k] / 60:.1f} min" if result.failed[k] else "")
        print(f"{label}: eroded {1e3 * result.eroded_mass[-1, k]:.2f} g, axial strain "
              f"{100 * result.axial_strain[-1, k]:.3f} %, K {result.hydraulic_conductivity[-1, k]:.3e} m/s"
              f"{failure}")
    for path in files:
        print(f"wrote {path}")
    return 0


# ---------------------------------------------------------------- triaxial
def _triaxial(args) -> int:
    from .config import read_run_file
    from .triaxial_runs import run_triaxial_config, write_triaxial_outputs

    from .cost import check_triaxial_cost

    cfg = read_run_file(args.run_file, kind="triaxial")
    directory = Path(args.out or cfg["output"]["directory"])
    check_triaxial_cost(cfg, force=args.force, directory=directory)
    result, labels = run_triaxial_config(cfg)
    for path in write_triaxial_outputs(result, labels, directory, cfg):
        print(f"wrote {path}")
    return 0


# ---------------------------------------------------------------- calibrate
def _add_calibrate(sub) -> None:
    from . import calibration

    parser = sub.add_parser("calibrate", help="fit Eq. 2 to m_inf rows and Eq. 1 to m_e(t) curves (CSV)",
                            description=calibration.__doc__,
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    calibration.add_arguments(parser)
    parser.set_defaults(handler=calibration.run_from_args)


# ---------------------------------------------------------------- mesh
def _add_mesh(sub) -> None:
    """``suffem mesh NAME --out FILE [options]``: one sub-parser per generator of
    :mod:`suffem.geometry`, its options made from the generator's parameters."""
    from . import geometry

    parser = sub.add_parser("mesh", help="write a gmsh mesh (.msh) of a built-in geometry (dam, tunnel, ...)",
                            description="Write a mesh with named physical groups: suffem mesh NAME --out FILE "
                                        "[options]; suffem mesh NAME --help lists the options. "
                                        "'suffem mesh list' lists the generators, 'suffem mesh info FILE' "
                                        "describes a .msh file (yours too).")
    kinds = parser.add_subparsers(dest="generator", metavar="NAME")
    kinds.add_parser("list", help="list the generators").set_defaults(handler=_mesh_list)
    p = kinds.add_parser("info", help="cells and named groups of a .msh file")
    p.add_argument("file")
    p.set_defaults(handler=_mesh_info)
    for name in geometry.GENERATORS:
        p = kinds.add_parser(name, help=geometry.generator_summary(name),
                             description=inspect.getdoc(geometry.GENERATORS[name]),
                             formatter_class=argparse.RawDescriptionHelpFormatter)
        p.add_argument("--out", required=True, metavar="FILE", help="the .msh file to write")
        for param, default, unit, text in geometry.generator_parameters(name):
            if isinstance(default, tuple):
                kind, shown = _float_list, ",".join(f"{v:g}" for v in default) or "none"
            else:
                kind, shown = type(default), default
            p.add_argument("--" + param.replace("_", "-"), dest=param, type=kind, default=default,
                           metavar=kind.__name__.upper().strip("_"),
                           help=f"{text} [{unit}] (default: {shown})")
        p.set_defaults(handler=_mesh_write, mesh_generator=name)
    parser.set_defaults(handler=lambda args: parser.print_help() or 0)


def _float_list(text: str) -> tuple:
    try:
        return tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"comma-separated numbers expected (got {text!r})") from None


def _mesh_list(args) -> int:
    from . import geometry

    for name in geometry.GENERATORS:
        print(f"{name:10s} {geometry.generator_summary(name)}")
    return 0


def _print_msh(path) -> None:
    from . import geometry

    info = geometry.describe_msh(path)
    cells = {1: "segments", 2: "triangles", 3: "tetrahedra"}.get(info["dim"], "cells")
    print(f"{path}: {info['cells']} {cells}, {info['nodes']} nodes ({info['dim']}D)")
    print("  cell groups:  " + (", ".join(f"{k} ({n})" for k, n in info["cell_groups"].items()) or "(none)"))
    print("  facet groups: " + (", ".join(f"{k} ({n})" for k, n in info["facet_groups"].items()) or "(none)"))


def _mesh_info(args) -> int:
    _print_msh(args.file)
    return 0


def _mesh_write(args) -> int:
    from . import geometry

    name = args.mesh_generator
    params = {p: getattr(args, p) for p, *_ in geometry.generator_parameters(name)}
    path = geometry.write_msh(name, args.out, **params)
    print("wrote ", end="")
    _print_msh(path)
    return 0


_EXIT_CODES_TEXT = """\
SIGTERM, SIGINT or SIGUSR1 stop a run after the step under way, with a checkpoint (a second
signal stops at once); under Open MPI's mpirun send SIGUSR1 (mpirun follows SIGTERM with SIGKILL).

exit codes: 0 completed; 1 the soil failed (with --fail-on-failure); 2 refused input (scene,
files, output folder); 3 a step or a solver failed; 4 the record could not be written (disk
full); 5 internal error (a bug: rerun with --debug); 128 + N stopped by signal N (130 SIGINT,
138 SIGUSR1, 143 SIGTERM). After 3, 4 and 128 + N: suffem run SCENE --restart."""


FORCE_HELP = ("run even when the cost estimate (suffem check shows it) is far beyond this machine: "
              "memory, disk, millions of steps")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="suffem", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"suffem {__version__}")
    parser.add_argument("--debug", action="store_true",
                        help="show the Python traceback of an error")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("params", help="list the shipped parameter sets or show one")
    p.add_argument("action", choices=("list", "show"))
    p.add_argument("name", nargs="?", help="set name (for show)")
    p.set_defaults(handler=_params)

    p = sub.add_parser("check", help="validate a scene or run file without running it")
    p.add_argument("run_file", help="a TOML scene (see scenes/) or run file (kind = 'rev' or 'triaxial')")
    p.set_defaults(handler=_check)

    p = sub.add_parser("run", help="run a finite-element scene (also under mpirun -n N)",
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       description="Run the scene described by a TOML file: mesh, materials per zone, "
                                   "physics switches, boundary conditions,\nschedules, outputs. See the "
                                   "files in scenes/ for every section; `suffem check SCENE` validates one "
                                   "first.\nWrites fields.xdmf (ParaView), integrals.csv, summary.json, "
                                   "checkpoint.h5 and PNG figures, as it goes.\n\n"
                                   "PETSc options go after the scene, each solver's under its prefix, "
                                   "suffem_flow_, suffem_transport_,\nsuffem_mech_ (e.g. "
                                   "-suffem_mech_ksp_monitor -log_view); a scene's [solver.petsc.flow] etc. "
                                   "set them too.\n\n" + _EXIT_CODES_TEXT)
    p.add_argument("scene")
    p.add_argument("--out", help="output directory (default: the scene's output.directory)")
    p.add_argument("--restart", action="store_true",
                   help="continue the run in the output directory from its last checkpoint (checkpoint.h5): "
                        "after a stop signal, a failed step (change the [solver] or [time] keys first) or "
                        "to go on beyond time.end")
    p.add_argument("--overwrite", action="store_true",
                   help="replace the results of an earlier run in the output directory (else it is refused)")
    p.add_argument("--fail-on-failure", action="store_true",
                   help="exit 1 when the soil failed during the run (default: a reported event, exit 0)")
    p.add_argument("--force", action="store_true", help=FORCE_HELP)
    p.set_defaults(handler=_run)

    _add_plot(sub)

    p = sub.add_parser("rev", help="REV suffusion test at constant stress (paper Sec. 3.4, 4.2)",
                       description="Run a REV suffusion test described by a TOML run file; "
                                   "see demos/rev_sec42.toml for every key.")
    p.add_argument("run_file")
    p.add_argument("--out", help="output directory (default: the run file's output.directory)")
    p.add_argument("--no-figure", action="store_true", help="skip the PNG")
    p.add_argument("--force", action="store_true", help=FORCE_HELP)
    p.set_defaults(handler=_rev)

    p = sub.add_parser("triaxial", help="strain-controlled drained triaxial test of the point model",
                       description="Run drained triaxial tests described by a TOML run file; "
                                   "see demos/triaxial.toml for every key.")
    p.add_argument("run_file")
    p.add_argument("--out", help="output directory")
    p.add_argument("--force", action="store_true", help=FORCE_HELP)
    p.set_defaults(handler=_triaxial)

    _add_calibrate(sub)
    _add_mesh(sub)
    for command in sub.choices.values():  # --debug after the subcommand too
        command.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                             help="show the Python traceback of an error")
    return parser


def _is_option(token: str) -> bool:
    """-ksp_monitor is an option, -1e-8 a value."""
    try:
        float(token)
        return False
    except ValueError:
        return token.startswith("-") and not token.startswith("--")


def _option_pairs(tokens: list[str]) -> list[tuple[str, str]]:
    """[(name, value)] of PETSc command-line options, "" for a flag: -a 1 -b -c x."""
    pairs, k = [], 0
    while k < len(tokens):
        value = tokens[k + 1] if k + 1 < len(tokens) and not _is_option(tokens[k + 1]) else ""
        pairs.append((tokens[k][1:], value))
        k += 2 if value else 1
    return pairs


def _start_petsc(tokens: list[str]) -> list[str]:
    """Hand the command line's PETSc options to PETSc as it starts (petsc4py.init), so that
    -log_view and the solvers' prefixed options (suffem.fe.solvers) reach it. Where PETSc is
    already running (a test calling main), put them into its database instead; returns the names
    put there, for the caller to take out again."""
    import petsc4py

    petsc4py.init([sys.argv[0]] + tokens)
    from .fe.solvers import insert_options

    return insert_options(dict(_option_pairs(tokens)))


def main(argv=None) -> int:
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if extra and not (args.command == "run" and _is_option(extra[0])):
        parser.error(f"unrecognized arguments: {' '.join(extra)} (PETSc options such as -suffem_mech_ksp_monitor "
                     f"or -log_view go after `suffem run SCENE`)")
    if args.command is None:
        parser.print_help()
        return 0
    added = []
    try:
        added = _start_petsc(extra) if extra else []
        return args.handler(args)
    except BaseException as err:  # noqa: BLE001  (every way out is one line and an exit code)
        if isinstance(err, SystemExit):
            raise
        from .lifecycle import report_error

        return report_error(err, args.command, debug=args.debug)
    finally:
        if added:
            from .fe.solvers import remove_options

            remove_options(added)


if __name__ == "__main__":
    sys.exit(main())
