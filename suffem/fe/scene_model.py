"""From a validated scene (suffem.scene) to a running finite-element model, and its outputs.

Only the physics a scene switches on is built: without erosion no erosion law is evaluated and
no transport is assembled; without transport eroded fines leave at once; without mechanics no
displacement space, quadrature state or elasticity matrix exists (p' and q then come from
[stress]). ``describe_model`` lists what a built model holds, which is what the tests check.
"""
from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
from mpi4py import MPI

from ..errors import SuffemInputError
from ..random_fields import gaussian_random_field
from ..scene import make_schedule, schedule_breakpoints
from .coupling import CouplingOptions, Material, MechanicsSetup, SuffusionModel
from .flow import FlowBC, UnconfinedSeepage
from .output import IntegralsCsv, XdmfSeries
from .stress import GeostaticStress, UniformStress


# ---------------------------------------------------------------- mesh
def build_scene_domain(scene: dict, comm=MPI.COMM_WORLD):
    """The scene's mesh as a Domain: built by its generator, or read from its .msh file."""
    mesh = scene["mesh"]
    if mesh["generator"]:
        from ..geometry import build_domain

        return build_domain(mesh["generator"], comm=comm, **mesh["parameters"])
    from .domain import from_gmsh_file

    return from_gmsh_file(mesh["file"], comm=comm)


def check_against_mesh(scene: dict, domain) -> None:
    """Every boundary group and zone the scene names exists in the mesh, and every zone of the
    mesh has a material (a mesh without zones takes a single material everywhere)."""
    facets = sorted(domain.facet_names)
    for group in scene["flow"]["boundary"]:
        if group not in domain.facet_names:
            raise SuffemInputError(f"flow.boundary.{group}: the mesh has no facet group {group!r}; "
                                   f"allowed: {', '.join(facets)}")
    if scene["physics"]["mechanics"]:
        for name, bc in scene["mechanics"]["boundary"].items():
            if bc["group"] not in domain.facet_names:
                raise SuffemInputError(f"mechanics.boundary.{name}: the mesh has no facet group "
                                       f"{bc['group']!r}; allowed: {', '.join(facets)}")
    zones = list(scene["materials"])
    if len(zones) == 1 and zones[0] not in domain.cell_names:
        return  # one material that is not a zone's name covers the whole mesh
    if not domain.cell_names:
        if len(zones) > 1:
            raise SuffemInputError(f"materials: the mesh names no zones (cell groups), so give one material; "
                                   f"got {', '.join(zones)}")
        return
    for zone in zones:
        if zone not in domain.cell_names:
            raise SuffemInputError(f"materials.{zone}: the mesh has no zone (cell group) {zone!r}; "
                                   f"allowed: {', '.join(sorted(domain.cell_names))}")
    missing = sorted(set(domain.cell_names) - set(zones))
    if missing and len(zones) > 1:
        raise SuffemInputError(f"materials: zone(s) {', '.join(missing)} of the mesh have no material; "
                               f"given: {', '.join(zones)}")


# ---------------------------------------------------------------- model
def _time_function(scene, bc, scale=1.0):
    if bc.get("schedule"):
        f = make_schedule(scene["schedules"][bc["schedule"]], scene["time"])
        return (lambda t: scale * f(t)) if scale != 1.0 else f
    return scale * bc["value"]


def _materials(scene, domain):
    """({zone: Material}, None) for a zoned model, or (None, Material) when one material covers
    the whole mesh (the mesh names no zones, or the one material is not named after a zone)."""
    erosion = scene["physics"]["erosion"]
    materials = {name: Material(m["pset"], erodible=m["erodible"] and erosion)
                 for name, m in scene["materials"].items()}
    if not domain.cell_names or (len(materials) == 1 and next(iter(materials)) not in domain.cell_names):
        return None, next(iter(materials.values()))
    return materials, None


def _initial_fields(scene, model_points, zone_of_cell, zone_names):
    """Per-cell e0, fc0 from [initial] and [random_fields] (None where the sets' values hold)."""
    e0 = np.array([scene["materials"][z]["pset"].physical.e0 for z in zone_names])[zone_of_cell]
    fc0 = np.array([scene["materials"][z]["pset"].physical.fc0 for z in zone_names])[zone_of_cell]
    touched = False
    for k, zone in enumerate(zone_names):
        entry = scene["initial"].get(zone, {})
        for name, array in (("e0", e0), ("fc0", fc0)):
            if entry.get(name) is not None:
                array[zone_of_cell == k] = entry[name]
                touched = True
    for label, field in scene["random_fields"].items():
        values = gaussian_random_field(model_points, field["std"], field["correlation_length_m"],
                                       int(field["seed"]), int(field["modes"]))
        mask = np.isin(zone_of_cell, [zone_names.index(z) for z in field["zones"]])
        target = e0 if field["quantity"] == "e0" else fc0
        target[mask] += values[mask]
        touched = True
        low, high = (0.0, 5.0) if field["quantity"] == "e0" else (0.0, 1.0)
        if np.any(target[mask] <= low) or np.any(target[mask] >= high):
            raise SuffemInputError(
                f"random_fields.{label}: {field['quantity']} leaves ({low:g}, {high:g}) at some cells "
                f"(range {target[mask].min():.4g} to {target[mask].max():.4g}); lower std")
    return (e0, fc0) if touched else (None, None)


def _stress(scene, domain, pset, kind=None):
    """The [stress] state (kind: the [stress] table's, or the one given)."""
    cfg = scene["stress"]
    kind = kind or cfg["kind"]
    if kind == "uniform":
        return UniformStress(1e3 * cfg["p_kPa"], 1e3 * cfg["q_kPa"])
    if kind == "triaxial":
        return UniformStress.triaxial(1e3 * cfg["sigma3_kPa"], 1e3 * cfg["q_kPa"])
    phys = pset.physical
    surface = cfg["surface_m"]
    if surface is None:
        x = domain.mesh.geometry.x[:, domain.gdim - 1]
        surface = domain.comm.allreduce(float(x.max(initial=-math.inf)), op=MPI.MAX)
    gamma = (1.0 - phys.phi0) * (phys.rho_s - phys.rho_f) * phys.gravity
    return GeostaticStress(z_surface=surface, buoyant_unit_weight=gamma, K0=cfg["K0"],
                           surcharge=1e3 * cfg["surcharge_kPa"], p_min=1e3 * cfg["p_min_kPa"])


def _cell_sizes(domain) -> np.ndarray:
    """Diameter of every local cell (owned and ghost), in DG0 dof order [m]."""
    from . import compat

    V0 = compat.function_space(domain.mesh, "DG", 0)
    cells = np.arange(compat.num_local_cells(domain.mesh))
    out = np.empty(cells.size)
    out[compat.cell_dofs(V0)[:, 0]] = compat.cell_diameters(domain.mesh, cells)
    return out


def build_model(scene: dict, domain) -> SuffusionModel:
    """The coupled model of a validated scene on its (checked) domain."""
    check_against_mesh(scene, domain)
    physics, solver, t = scene["physics"], scene["solver"], scene["time"]
    unconfined = None
    if physics["unconfined"]:
        cfg = scene["unconfined"]
        transition = cfg["transition_m"] or 2.0 * _cell_sizes(domain)
        unconfined = UnconfinedSeepage(law=cfg["law"], k_residual=cfg["k_residual"], transition=transition,
                                       alpha=cfg["alpha_1_m"], n=cfg["n"], relaxation=cfg["relaxation"],
                                       anderson_depth=int(cfg["anderson_depth"]))
    options = CouplingOptions(
        transport=physics["transport"], scheme=solver["transport_scheme"], dispersion=solver["dispersion_m2_s"],
        gravity=physics["gravity"], iterate=solver["coupling"] == "iterated", coupling_tol=solver["coupling_tol"],
        dt_initial=t["dt_initial_s"], dt_min=t["dt_min_s"], dt_max=t["dt_max_s"],
        max_erosion_increment=solver["max_erosion_increment"], pressure_degree=int(solver["pressure_degree"]),
        stagger=solver["stagger"] == "iterated", stagger_tol=solver["stagger_tol"], unconfined=unconfined,
        flow_solver=solver["flow_solver"], bound_tolerance=solver["bound_tolerance"])
    bcs = [FlowBC(group, bc["kind"], _time_function(scene, bc), conductance=bc["conductance_1_s"] or 0.0)
           for group, bc in scene["flow"]["boundary"].items()]
    materials, single = _materials(scene, domain)
    pset = (single or next(iter(materials.values()))).pset
    mechanics = None
    if physics["mechanics"]:
        mechanics = _mechanics_setup(scene, domain, pset)
    # per-cell initial fields need the cell points and zones: a throw-away DG0 space gives both
    from . import compat

    V0 = compat.function_space(domain.mesh, "DG", 0)
    points = V0.tabulate_dof_coordinates()[:, : domain.gdim]
    names = list(scene["materials"])
    zone_of_cell = domain.cell_zones(V0, names) if materials is not None else np.zeros(points.shape[0], dtype=int)
    e0, fc0 = _initial_fields(scene, points, np.maximum(zone_of_cell, 0), names)
    stress = None if mechanics is not None else _stress(scene, domain, pset)
    return SuffusionModel(domain, single, bcs, stress, options, e0=e0, fc0=fc0, mechanics=mechanics,
                          materials=materials)


def _mechanics_setup(scene, domain, pset) -> MechanicsSetup:
    from .mechanics import MechanicsBC

    cfg = scene["mechanics"]
    bcs = []
    for name, bc in cfg["boundary"].items():
        value = None
        if bc["kind"] == "pressure":
            value = 1e3 * bc["value_kPa"]
        elif bc["kind"] == "displacement":
            value = bc["value_m"]
        axis = None if bc["axis"] is None else int(bc["axis"])
        point = None if bc["point"] is None else tuple(bc["point"])
        bcs.append(MechanicsBC(bc["group"], bc["kind"], value, axis=axis, point=point))
    if cfg["initial_stress"]["kind"] == "geostatic":
        initial = _stress(scene, domain, pset, kind="geostatic")
    else:
        sigma3, q = 1e3 * cfg["initial_stress"]["sigma3_kPa"], 1e3 * cfg["initial_stress"]["q_kPa"]
        initial = np.array([-sigma3, -sigma3, -(sigma3 + q), 0.0, 0.0, 0.0])
    return MechanicsSetup(bcs, initial, seepage_force=cfg["seepage_force"], self_weight=cfg["self_weight"],
                          equilibrate=cfg["equilibrate"], solver=scene["solver"]["mechanics_solver"])


def describe_model(model) -> dict:
    """What a built model holds: which physics were compiled, and their sizes."""
    return {
        "pressure_dofs": model.domain.comm.allreduce(model.flow.V.dofmap.index_map.size_local, op=MPI.SUM),
        "erosion_zones": sum(1 for _, _, law in model.zones if law is not None),
        "transport": model.transport is not None,
        "mechanics": model.mechanics is not None,
        "displacement_dofs": (0 if model.mechanics is None else model.domain.comm.allreduce(
            model.mechanics.V.dofmap.index_map.size_local * model.mechanics.V.dofmap.index_map_bs, op=MPI.SUM)),
        "unconfined": model.flow.unconfined is not None,
        "cells": model.domain.comm.allreduce(model.n_owned, op=MPI.SUM),
        "flow_solver": model.flow.solver,  # what "auto" chose
    }


# ---------------------------------------------------------------- running
class Progress:
    """Progress lines on rank 0, at most every ``interval`` seconds of wall time.

    Called on every rank with the step's row of integrals (already reduced): it makes no
    collective call itself, since only rank 0 decides, by its own clock, to print."""

    def __init__(self, comm, t_end, interval=2.0, stream=print):
        self.comm, self.t_end, self.interval, self.stream = comm, t_end, interval, stream
        self.start = self.last = time.perf_counter()
        self.steps = 0

    def __call__(self, model, report, row, force=False):
        self.steps += 1
        now = time.perf_counter()
        if self.comm.rank != 0 or not (force or now - self.last >= self.interval):
            return
        self.last = now
        elapsed = now - self.start
        fraction = model.t / self.t_end
        left = elapsed * (1.0 - fraction) / fraction if fraction > 0 else math.nan
        extra = ""
        if model.mechanics is not None:
            extra = f"  stagger {report.stagger_iterations}  newton {report.newton_iterations}"
        self.stream(f"step {self.steps:5d}  t = {model.t:10.4g} s ({100 * fraction:5.1f} %)  dt = {report.dt:8.3g} s  "
                    f"coupling {report.iterations}{extra}  rejected {report.rejections}  "
                    f"eroded {100 * row['eroded_fraction']:.3f} %  "
                    f"elapsed {elapsed:6.1f} s  left ~{left:6.0f} s")


def run_scene(scene: dict, comm=MPI.COMM_WORLD, out=None, stream=print, progress_interval: float = 2.0) -> dict:
    """Build and run a validated scene; write XDMF, CSV, summary.json and figures. Returns the summary."""
    wall = time.perf_counter()
    out = Path(out or scene["output"]["directory"])
    domain = build_scene_domain(scene, comm)
    model = build_model(scene, domain)
    built = describe_model(model)
    t_end = scene["time"]["end_s"]
    if comm.rank == 0:
        stream(f"{scene['name']}: {built['cells']} cells, physics: " + ", ".join(
            k for k in ("erosion", "transport", "mechanics", "unconfined")
            if (built["erosion_zones"] if k == "erosion" else built[k])) + f"; to t = {t_end:g} s")
    csv = IntegralsCsv(out / "integrals.csv", comm)
    xdmf = XdmfSeries(model, out / "fields.xdmf") if scene["output"]["xdmf"] else None
    every = scene["output"]["every_s"]
    frames = list(np.arange(every, t_end * (1 - 1e-12), every))
    if xdmf is not None:
        xdmf.write(0.0)
    progress = Progress(comm, t_end, interval=progress_interval, stream=stream)
    next_frame = [0]

    def on_step(m, report):
        row = csv.append(m, report)
        progress(m, report, row)
        if xdmf is not None and next_frame[0] < len(frames) and m.t >= frames[next_frame[0]] * (1 - 1e-12):
            xdmf.write(m.t)
            next_frame[0] += 1

    breakpoints = sorted(set(schedule_breakpoints(scene)) | set(frames))
    reports = model.run(t_end, on_step=on_step, breakpoints=breakpoints)
    if xdmf is not None:
        if not frames or frames[-1] < model.t:
            xdmf.write(model.t)
        xdmf.close()
    csv.write()
    integrals = model.integrals()
    summary = {
        "scene": scene["path"], "title": scene["title"], "ranks": comm.size, "model": built,
        "t_end_s": model.t, "steps": len(reports), "rejections": model.total_rejections,
        "wall_time_s": time.perf_counter() - wall, "failure": model.failure,
        "eroded_fraction": integrals["eroded_fraction"],
        "eroded_volume_m3": model.initial_fines - model.fines_in_skeleton(),
        "fines_balance_error": integrals["fines_balance_error"],
        "discharge_m3_s": dict(model.discharge or {}),
        "water_balance_error": _water_balance(model),
        "settlement_and_heave_m": model.vertical_movement() if model.mechanics is not None else None,
    }
    files = [csv.path]
    if xdmf is not None:
        files.append(xdmf.path)
    if scene["output"]["figures"]:
        files += write_figures(model, csv.rows, out, scene["title"] or scene["name"])
    if comm.rank == 0:
        out.mkdir(parents=True, exist_ok=True)
        (out / "summary.json").write_text(json.dumps(summary, indent=2, default=float) + "\n")
        files.append(out / "summary.json")
        fail = (f", FAILED at t = {model.failure['time']:g} s" if model.failure else "")
        stream(f"done: {len(reports)} steps ({model.total_rejections} rejected) in {summary['wall_time_s']:.1f} s; "
               f"eroded {100 * summary['eroded_fraction']:.3f} % of the fines; fines balance "
               f"{summary['fines_balance_error']:.1e}; water balance {summary['water_balance_error']:.1e}{fail}")
        for path in files:
            if path is not None:
                stream(f"wrote {path}")
    return summary


def _water_balance(model) -> float:
    """Sum of the boundary discharges (plus sources) over the largest one [-]: ~0 in steady flow."""
    discharge = model.discharge or {}
    scale = max((abs(v) for v in discharge.values()), default=0.0)
    return sum(discharge.values()) / scale if scale > 0 else 0.0


def write_figures(model, rows, out: Path, title: str):
    """history.png (integrals against time) and, in 2D, fields.png (cell fields at the end)."""
    files = []
    if model.domain.gdim == 2:
        from .figures import plot_cell_fields
        from . import compat
        import dolfinx

        conductivity = dolfinx.fem.Function(model.V0, name="K")
        conductivity.interpolate(compat.expression(model.flow.hydraulic_conductivity(), model.V0))
        fields = {"eroded fraction of the fines m_e [-]": model.m_e, "porosity [-]": model.phi,
                  "hydraulic conductivity (saturated) [m/s]": conductivity, "Darcy speed [m/s]": model.speed}
        if model.flow.unconfined is not None:
            log_kr = dolfinx.fem.Function(model.V0)
            log_kr.x.array[:] = np.log10(model.flow.k_r.x.array)
            fields["log10 relative permeability (0: below the phreatic surface)"] = log_kr
            del fields["porosity [-]"]
        files.append(plot_cell_fields(fields, out / "fields.png", title=f"{title}, t = {model.t:g} s"))
    if model.domain.comm.rank == 0 and rows:
        files.append(history_figure(rows, out / "history.png", title))
    return [f for f in files if f is not None]


def history_figure(rows, path, title):
    """Eroded fines, discharge per group and fines volumes against time, from the CSV rows."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from ..plotting import save_figure

    t = np.array([r["t_s"] for r in rows])
    scale, unit = (86400.0, "d") if t[-1] > 5 * 86400 else (3600.0, "h") if t[-1] > 5 * 3600 else (60.0, "min")
    mechanics = "settlement_m" in rows[0]
    fig, axes = plt.subplots(1, 4 if mechanics else 3, figsize=(17 if mechanics else 13, 3.8))
    axes[0].plot(t / scale, [100 * r["eroded_fraction"] for r in rows])
    axes[0].set_ylabel("eroded fines [% of initial]")
    for name in [k for k in rows[0] if k.startswith("discharge_")]:
        values = np.array([r[name] for r in rows])
        if np.max(np.abs(values)) > 0:
            axes[1].plot(t / scale, values, label=name[len("discharge_"):])
    axes[1].set_ylabel("water outflow per group [m3/s (per m)]")
    axes[1].legend(fontsize=7)
    axes[2].plot(t / scale, [r["fines_outflow_cumulative"] for r in rows], label="left the domain")
    for name in [k for k in rows[0] if k.startswith("fines_out_")]:
        values = np.array([r.get(name, 0.0) for r in rows])
        if values[-1] > 1e-3 * max(rows[-1]["fines_outflow_cumulative"], 1e-300):
            axes[2].plot(t / scale, values, "--", label=f"through {name[len('fines_out_'):]}")
    axes[2].plot(t / scale, [r["fines_suspension"] for r in rows], label="in suspension")
    axes[2].set_ylabel("fines volume [m3 (per m)]")
    axes[2].legend(fontsize=7)
    if mechanics:
        axes[3].plot(t / scale, [1e3 * r["settlement_m"] for r in rows], label="settlement (largest)")
        axes[3].plot(t / scale, [1e3 * r["heave_m"] for r in rows], label="heave (largest)")
        axes[3].set_ylabel("vertical movement [mm]")
        axes[3].legend(fontsize=7)
    for ax in axes:
        ax.set_xlabel(f"time [{unit}]")
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, path)
