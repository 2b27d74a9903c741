"""Quasi-static small-strain mechanics of the soil skeleton (docs/theory.md sections 4, 7 and 8).

Equilibrium in Terzaghi effective stress, tension positive: total stress = sigma' - p_w I. With the
displacement u and a test function v,

    F(u; v) = int sigma'(u) : eps(v) dx - [seepage_force] int p_w div(v) dx
              - int b . v dx - sum of int t . v ds = 0,

b the body force (rho_sat g, or the buoyant weight when the pore pressure is left out) and t the
tractions of the boundary conditions. sigma' comes from the exponential critical-state model of
:mod:`suffem.constitutive` at every quadrature point (backward-Euler return mapping, consistent
tangent, moduli and M_p, M_pt frozen at the start of the step).

Discretisation
- u in vector P2 (``degree``, default 2). P2 avoids the volumetric locking of P1 tetrahedra near
  critical state, where the plastic flow is isochoric: with P1 a cell has one constant strain and
  the incompressibility constraint locks the mesh (too stiff, spurious peaks); P2 has enough
  displacement modes per constrained point.
- Stress (6 Mandel components), tangent (6 x 6) and the scalar internal variables live at the
  points of the "default" quadrature rule of ``quadrature_degree`` (2: 4 points per tetrahedron,
  3 per triangle), in quadrature spaces (:mod:`suffem.fe.compat`). Every volume form of the stress
  uses ``dx(metadata={"quadrature_degree": qd, "quadrature_scheme": "default"})``, so it integrates
  at exactly those points. With P2 and degree 2 the elastic stiffness is integrated exactly and the
  element has no spurious zero-energy modes (4 points x 6 strains = 24 = 30 dofs - 6 rigid modes).
- The strains at the points come from a compiled Expression of the Mandel strain of u evaluated on
  all local cells; the state arrays (N = cells x points, cell-major, owned cells first) are NumPy
  arrays mapped to the quadrature-function dofs by an index map computed once (DOLFINx 0.5 cannot
  interpolate into quadrature spaces).
- Mandel notation (11, 22, 33, 23, 13, 12; shear times sqrt 2): A:B is the dot product of the
  6-vectors, so sigma':eps(v) = dot(sigma_mandel, eps_mandel(v)). In 2D (plane strain) eps33 =
  eps23 = eps13 = 0, still with 6 components: the out-of-plane stress is carried by the model.

Newton
- Residual with the return-mapped stress; Jacobian int (C_tan eps(du)) . eps(v) dx with the
  consistent tangent (not symmetric: the flow is non-associated). Dirichlet values enter through
  lifting in the first iteration, so a strain-controlled step starts from a consistent predictor.
- Each solve starts from the committed displacement and the committed state: not committing is
  rejecting. The residual is measured at the free dofs relative to the larger of the internal
  force vector (reactions included) and the external load, both at the start of the solve.
- A point whose return mapping fails (``info.failed``), a linear solver failure or no convergence
  in ``max_iterations`` ends the solve with ``converged = False`` (the caller cuts the step); the
  committed state is untouched and nothing becomes NaN.
- Linear solver: direct (MUMPS where PETSc has it, else PETSc LU) by default; "gmres" for large
  problems: in 3D GAMG with the rigid-body near-nullspace on the nodal (block size 3) matrix, in
  2D BoomerAMG, the hierarchy lagged across Newton and stagger iterations and GMRES started from
  the previous solve's corrections (:meth:`SkeletonMechanics._make_solver`, ``_linear_solve``).

Boundary conditions by facet-group name (:class:`MechanicsBC`): "pressure" (normal compressive
traction [Pa]), "traction" (vector [Pa]), "fixed" (u = 0), "roller" (zero displacement along
``axis`` on a plane normal to that axis: a symmetry plane), "displacement" (u along ``axis`` =
value [m], for strain control). "fixed", "roller" and "displacement" may be restricted to the node
of the group nearest a ``point``: three such point constraints (statically determinate) remove the
rigid-body modes that frictionless platens leave free without changing the deformation.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import dolfinx
import dolfinx.fem.petsc
import numpy as np
import ufl
from mpi4py import MPI
from petsc4py import PETSc

from ..constitutive import (
    IDENTITY,
    MaterialState,
    ReturnInfo,
    bulk_modulus,
    elastic_stiffness,
    invariants,
    plastic_shear_strain_at,
    shifted,
    step_moduli,
    stress_update_with_attraction,
)
from ..errors import SuffemInputError
from ..parameters import CriticalStateParameters
from . import compat
from .domain import Domain
from .petsc_support import has_hypre, has_mumps
from .solvers import create_ksp

BC_KINDS = ("pressure", "traction", "water", "fixed", "roller", "displacement")
DIRICHLET_KINDS = ("fixed", "roller", "displacement")
SOLVERS = ("lu", "gmres")
AMG_TYPES = ("auto", "hypre", "gamg", "lu")  # preconditioner of "gmres"; auto: see _make_solver
PC_REUSE = ("none", "newton", "lagged")  # when "gmres" builds a new AMG hierarchy, see solve()
MANDEL = 6
SQRT2 = math.sqrt(2.0)
RIGID_MODE_NAMES = {
    2: ("translation along x", "translation along y", "rotation about z"),
    3: ("translation along x", "translation along y", "translation along z",
        "rotation about z", "rotation about y", "rotation about x"),
}
# a Newton solve whose residual fell by less than STALL_REDUCTION over STALL_WINDOW iterations,
# after STALL_ITERATIONS, restarts its linear solver (fresh AMG hierarchy, no Krylov guesses)
STALL_ITERATIONS, STALL_WINDOW, STALL_REDUCTION = 6, 3, 0.1
MAX_BACKTRACKS = 4  # halvings of a Newton correction whose return mapping fails or that does not descend
DESCENT = 1e-4  # a correction of length s must cut the residual by DESCENT s (Armijo)
GHOST_STIFFNESS = 1e-6  # a cell not built yet (staged construction): of the set's K0, G0 [-]
PLANE_TOLERANCE = 1e-8  # relative spread of a roller group along its axis (times the domain size)


@dataclass
class MechanicsBC:
    """One boundary condition of kind ``kind`` (BC_KINDS) on the facet group ``boundary``.

    value: "pressure" a float [Pa] (compressive, along -n) or a callable of time t [s];
           "traction" a vector [Pa] or a callable of t returning one; "water" the level [m] of
           the water standing on the group (a reservoir): the hydrostatic pressure
           unit_weight (level - z) where the face lies below it, none above; "displacement" a
           float [m] or a callable of t; none for "fixed" and "roller" (zero).
    unit_weight: "water": rho_f g of the water [N/m3].
    axis:  the coordinate (0, 1, 2) of "roller" (normal to its plane) and "displacement".
    point: for "fixed", "roller", "displacement": apply only at the group's node nearest this point
           (coordinates [m]), to pin rigid-body modes.
    """

    boundary: str
    kind: str
    value: object = None
    axis: int | None = None
    point: tuple | None = None
    unit_weight: float = 9810.0

    def value_at(self, t: float):
        """The value at time t: a float, or an array for "traction"; 0 for "fixed" and "roller"."""
        if self.kind in ("fixed", "roller"):
            return 0.0
        value = self.value(t) if callable(self.value) else self.value
        if self.kind == "traction":
            return np.asarray(value, dtype=float)
        return float(value)


@dataclass
class NewtonReport:
    """Outcome of one :meth:`SkeletonMechanics.solve`.

    converged      the residual reached the tolerance with every point returned
    iterations     linear solves made
    residuals      relative residual before each linear solve and after the last one [-]
    failed_points  points (owned, summed over ranks) whose return mapping failed
    seconds        wall time by part: strain, return_mapping (stress update + tangent), scatter,
                   assembly, solve, total [s]
    reason         why it stopped, in words
    backtracks     halvings of corrections whose return mapping failed somewhere or that did
                   not lower the residual
    linear_iterations  Krylov iterations summed over the solve (1 per solve for "lu")
    """

    converged: bool
    iterations: int
    residuals: list
    failed_points: int = 0
    seconds: dict = field(default_factory=dict)
    reason: str = ""
    backtracks: int = 0
    linear_iterations: int = 0


def eps_mandel(u, gdim: int):
    """The small strain of u as a UFL Mandel 6-vector (11, 22, 33, 23, 13, 12; shear x sqrt 2).

    2D is plane strain: eps33 = eps23 = eps13 = 0.
    """
    e = ufl.sym(ufl.grad(u))
    if gdim == 3:
        return ufl.as_vector([e[0, 0], e[1, 1], e[2, 2], SQRT2 * e[1, 2], SQRT2 * e[0, 2], SQRT2 * e[0, 1]])
    if gdim == 2:
        zero = 0.0 * e[0, 0]
        return ufl.as_vector([e[0, 0], e[1, 1], zero, zero, zero, SQRT2 * e[0, 1]])
    raise SuffemInputError(f"mechanics: the mesh must be 2D or 3D (got gdim = {gdim})")


# ---------------------------------------------------------------- input checks
def _fail(bc: MechanicsBC, text: str):
    raise SuffemInputError(f"mechanics boundary {bc.boundary!r}: {text}")


def _is_number(x) -> bool:
    # never float() a UFL expression: UFL 2022 then tries to evaluate it symbolically
    if not isinstance(x, (int, float, np.integer, np.floating)) or isinstance(x, bool):
        return False
    return bool(np.isfinite(float(x)))


def validate_bcs(domain: Domain, bcs) -> None:
    """Check kinds, groups, axes and values before anything is assembled (messages name the group)."""
    gdim = domain.gdim
    axes = ", ".join(str(i) for i in range(gdim))
    if not isinstance(bcs, (list, tuple)):
        raise SuffemInputError(f"mechanics boundaries: must be a list of MechanicsBC (got {type(bcs).__name__})")
    seen = {}
    for bc in bcs:
        if not isinstance(bc, MechanicsBC):
            raise SuffemInputError(f"mechanics boundaries: each entry must be a MechanicsBC (got {bc!r})")
        if bc.kind not in BC_KINDS:
            _fail(bc, f"kind {bc.kind!r} unknown; allowed: {', '.join(BC_KINDS)}")
        try:
            domain.facet_id(bc.boundary)
        except SuffemInputError as err:
            raise SuffemInputError(f"mechanics {err}") from None
        needs_axis = bc.kind in ("roller", "displacement")
        if needs_axis and bc.axis is None:
            _fail(bc, f"kind {bc.kind!r} needs axis ({axes}: the coordinate "
                      f"{'normal to the plane' if bc.kind == 'roller' else 'that is prescribed'}), "
                      f"e.g. MechanicsBC({bc.boundary!r}, {bc.kind!r}, axis={gdim - 1}"
                      f"{', value=...' if bc.kind == 'displacement' else ''})")
        if needs_axis and (not isinstance(bc.axis, (int, np.integer)) or not 0 <= bc.axis < gdim):
            _fail(bc, f"axis must be one of {axes} (got {bc.axis!r})")
        if not needs_axis and bc.axis is not None:
            _fail(bc, f"kind {bc.kind!r} takes no axis (got axis={bc.axis!r}); axis is for roller, displacement")
        if bc.kind in ("fixed", "roller") and bc.value is not None and not (_is_number(bc.value)
                                                                          and float(bc.value) == 0.0):
            _fail(bc, f"kind {bc.kind!r} is a zero displacement and takes no value (got {bc.value!r}); "
                      f"use 'displacement' with axis and value")
        if bc.point is not None:
            if bc.kind not in DIRICHLET_KINDS:
                _fail(bc, f"point is only for {', '.join(DIRICHLET_KINDS)} (got kind {bc.kind!r})")
            point = np.asarray(bc.point, dtype=float).ravel()
            if point.size != gdim or not np.all(np.isfinite(point)):
                _fail(bc, f"point must be {gdim} finite coordinates [m] (got {bc.point!r})")
        if bc.kind in ("pressure", "displacement", "traction", "water"):
            if bc.value is None:
                _fail(bc, f"kind {bc.kind!r} needs a value")
            try:
                value = bc.value_at(0.0)
            except (TypeError, ValueError):
                shape = "a vector of %d numbers [Pa]" % gdim if bc.kind == "traction" else "a number"
                _fail(bc, f"value must be {shape} or a function of time t [s] returning one "
                          f"(got {bc.value!r})")
            value = np.atleast_1d(value)
            if bc.kind == "traction" and value.shape != (gdim,):
                _fail(bc, f"traction must be a vector of {gdim} numbers [Pa] (got {bc.value!r})")
            if not np.all(np.isfinite(value)):
                _fail(bc, f"value must be finite (got {bc.value!r})")
        key = (bc.boundary, bc.kind, bc.axis, None if bc.point is None else tuple(np.ravel(bc.point)))
        if bc.kind in DIRICHLET_KINDS and key in seen:
            _fail(bc, f"has the same {bc.kind!r} condition twice; give it once")
        seen[key] = bc
    if not any(bc.kind in DIRICHLET_KINDS for bc in bcs):
        raise SuffemInputError(
            "mechanics boundaries: no 'fixed', 'roller' or 'displacement' condition: "
            "the displacement is not determined (rigid-body motion is free)")


def _check_option(name, ok, allowed, got):
    if not ok:
        raise SuffemInputError(f"mechanics.{name}: must be {allowed} (got {got!r})")


def _merge_by_points(pieces, index_sets, n_points):
    """One array over n_points (or a tuple of them) from per-zone pieces and their points."""
    first = pieces[0]
    if isinstance(first, tuple):
        merged = [_merge_by_points([piece[i] for piece in pieces], index_sets, n_points)
                  for i in range(len(first))]
        return type(first)._make(merged) if hasattr(first, "_make") else tuple(merged)
    sample = np.asarray(first)
    out = np.empty((n_points,) + sample.shape[1:], dtype=sample.dtype)
    for piece, points in zip(pieces, index_sets):
        out[points] = piece
    return out


# ---------------------------------------------------------------- the problem
class SkeletonMechanics:
    """Quasi-static equilibrium of the skeleton with the critical-state model at the points.

    par: the CriticalStateParameters of the whole domain, or one per zone as a list of
    (CriticalStateParameters, local cells in DG0 dof order) covering every local cell: the
    stress update then runs zone by zone (vectorised within each zone).
    e, fc: per-cell arrays (owned and ghost cells, DG0 dof order of
    ``compat.function_space(mesh, "DG", 0)``) or scalars, broadcast to the cell's points.
    initial_stress: a (6,) tension-positive Mandel effective stress [Pa], or a callable of the
    point coordinates (N, gdim) returning (N, 6). The hardening variable starts on the yield
    surface of that stress, eps_d^p = -(M_p/k_p) ln(1 - eta/M_p) (Eq. 18), so the initial state is
    admissible; eta >= M_p anywhere is an input error. u = 0 belongs to the initial stress.
    pore_pressure: a number, UFL expression or Function [Pa] (gauge), or None; it enters the
    equilibrium when seepage_force is True (a Function is read at every assembly, so the coupling
    loop may update it in place). body_force: a vector [N/m3] (numbers or UFL), or None.

    Options: degree (of u, 2), quadrature_degree (2), solver "lu" (MUMPS, else PETSc LU on a
    gathered copy) or "gmres" (right-preconditioned, to linear_rtol of the true residual: inexact
    Newton; never far below the Newton tolerance) with amg "auto" (GAMG in 3D, BoomerAMG in 2D
    where PETSc has hypre, else GAMG), "hypre" or "gamg" (both get the rigid-body
    near-nullspace), pc_reuse "lagged" (default: the AMG hierarchy is kept while it works,
    rebuilt when the iterations grow or a solve fails), "newton" (rebuilt at the first
    iteration of each solve) or "none" (every linear solve), krylov_guess (True: GMRES starts
    from the previous solve's corrections, least-squares scaled), petsc_options (PETSc
    options under the prefix suffem_mech_, e.g. {"pc_gamg_threshold": 0.02}; suffem.fe.solvers), rtol (relative
    Newton residual, 1e-10), max_iterations (25). Why these defaults: :meth:`_make_solver`
    and benchmarks/README.md.

    tension_cutoff: a point pulled through p' = 0 (or -attraction) returns to the apex of the cone
    (zero effective stress: the skeleton has opened) instead of failing the solve
    (:func:`suffem.constitutive.stress_update`); ``last_info.apex`` marks those points.

    built: staged construction (:meth:`build`): a boolean per cell (DG0 order), the cells built
    at the start; the others are not there yet: a linear material GHOST_STIFFNESS times the soil's
    elastic stiffness, no weight, no pore pressure, until they are built. None: all built.

    Points and cells: N = n_cells x n_qp points in cell-major order over the local cells (owned
    first, then ghosts); per-cell arrays in and out are in DG0 dof order (self.V0).
    """

    def __init__(self, domain: Domain, par: CriticalStateParameters | list, bcs: list, e, fc, initial_stress, *,
                 degree: int = 2, quadrature_degree: int = 2, pore_pressure=None, seepage_force: bool = True,
                 body_force=None, solver: str = "lu", rtol: float = 1e-10, max_iterations: int = 25,
                 linear_rtol: float = 1e-6, amg: str = "auto", petsc_options: dict | None = None,
                 pc_reuse: str = "lagged", krylov_guess: bool = True, built=None,
                 tension_cutoff: bool = False):
        _check_option("tension_cutoff", isinstance(tension_cutoff, (bool, np.bool_)), "True or False", tension_cutoff)
        _check_option("degree", isinstance(degree, (int, np.integer)) and degree >= 1, "an integer >= 1", degree)
        _check_option("quadrature_degree", isinstance(quadrature_degree, (int, np.integer))
                      and quadrature_degree >= 1, "an integer >= 1", quadrature_degree)
        _check_option("solver", solver in SOLVERS, f"one of {', '.join(SOLVERS)}", solver)
        _check_option("amg", amg in AMG_TYPES, f"one of {', '.join(AMG_TYPES)}", amg)
        _check_option("pc_reuse", pc_reuse in PC_REUSE, f"one of {', '.join(PC_REUSE)}", pc_reuse)
        _check_option("krylov_guess", isinstance(krylov_guess, (bool, np.bool_)), "True or False", krylov_guess)
        _check_option("linear_rtol", _is_number(linear_rtol) and 0.0 < linear_rtol < 1.0, "in (0, 1)", linear_rtol)
        _check_option("petsc_options", petsc_options is None or isinstance(petsc_options, dict),
                      "a dict of PETSc options (without the leading '-') or None", petsc_options)
        _check_option("rtol", _is_number(rtol) and 0.0 < rtol < 1.0, "in (0, 1)", rtol)
        _check_option("max_iterations", isinstance(max_iterations, (int, np.integer)) and max_iterations >= 1,
                      "an integer >= 1", max_iterations)
        _check_option("seepage_force", isinstance(seepage_force, (bool, np.bool_)), "True or False", seepage_force)
        validate_bcs(domain, bcs)
        self.domain, self.bcs = domain, list(bcs)
        self.rtol, self.max_iterations, self.linear_rtol = float(rtol), int(max_iterations), float(linear_rtol)
        self.tension_cutoff = bool(tension_cutoff)
        mesh = domain.mesh
        self.mesh, self.comm, self.gdim = mesh, domain.comm, domain.gdim
        self.t = 0.0
        self.timings = {k: 0.0 for k in ("strain", "return_mapping", "scatter", "assembly", "solve")}

        # ---- spaces and the point layout
        self.V = compat.function_space(mesh, "P", degree, shape=(self.gdim,))
        self.V0 = compat.function_space(mesh, "DG", 0)
        self.Q6 = compat.quadrature_space(mesh, quadrature_degree, (MANDEL,))
        self.Q66 = compat.quadrature_space(mesh, quadrature_degree, (MANDEL, MANDEL))
        self.points, self.weights = compat.quadrature_rule(mesh, quadrature_degree)
        self.n_qp = self.weights.size
        self.n_cells = compat.num_local_cells(mesh)
        self.n_owned_cells = compat.num_owned_cells(mesh)
        self.n_points = self.n_cells * self.n_qp
        self.n_owned_points = self.n_owned_cells * self.n_qp
        self._dg0 = compat.cell_dofs(self.V0)[:, 0]  # cell -> DG0 dof
        # point (cell-major) -> block dof of each quadrature space; None where it is the identity
        self._q6_dofs = self._point_dofs(self.Q6)
        self._q66_dofs = self._point_dofs(self.Q66)
        self.u = dolfinx.fem.Function(self.V, name="displacement")
        self.sigma_q = dolfinx.fem.Function(self.Q6, name="effective_stress")
        self.tangent_q = dolfinx.fem.Function(self.Q66, name="tangent")
        self._u_committed = self.u.x.array.copy()
        self._strain_expr = dolfinx.fem.Expression(eps_mandel(self.u, self.gdim), self.points)

        # ---- the material state
        self._zones = self._point_zones(par)
        self._attraction = self._by_zone(lambda par, _, x: np.full(x.shape, par.attraction), None,
                                         np.zeros(self.n_points))
        e_pts = self._per_point("e", e)
        fc_pts = self._per_point("fc", fc)
        self._check_e_fc(e_pts, fc_pts)
        sigma0 = self._initial_stress(initial_stress)
        self._state = self._admissible_state(sigma0, e_pts, fc_pts)
        self._eps_committed = np.zeros((self.n_points, MANDEL))
        # the void ratio the committed elastic strain belongs to, and the strain the softer
        # skeleton takes at constant stress when erosion raises e (Eq. 19's -p'/K^2 dK term)
        self._e_reference = self._state.e.copy()
        self._fc_reference = self._state.fc.copy()  # and its fines content: restore() goes back to both
        self._e_initial = e_pts.copy()  # what a cell built later starts with (staged construction)
        self._eps_built = np.zeros((self.n_points, MANDEL))  # the strain at which each point was built
        self._eps_softening = None
        self._trial = None  # (state, strain, info) of the last converged solve, until commit
        # per cell: K_dr of the last converged solve's tangent [Pa], and of the committed one's
        self._drained_bulk = self._drained_bulk_committed = None
        self._elastic_bulk = None  # per point: the elastic K_dr of the committed state, computed when needed
        self.last_info = None  # ReturnInfo of the last return mapping
        self._scatter(self._state.sigma, None)
        self._staged(par, built)

        # ---- forms, compiled once
        v, du = ufl.TestFunction(self.V), ufl.TrialFunction(self.V)
        dxq = ufl.dx(domain=mesh, metadata={"quadrature_degree": int(quadrature_degree),
                                            "quadrature_scheme": "default"})
        dx = ufl.dx(domain=mesh)
        ds = domain.ds()
        eps_v = eps_mandel(v, self.gdim)
        f_int = ufl.dot(self.sigma_q, eps_v) * dxq
        if pore_pressure is not None and _is_number(pore_pressure):
            pore_pressure = dolfinx.fem.Constant(mesh, PETSc.ScalarType(float(pore_pressure)))
        self.pore_pressure, self.seepage_force = pore_pressure, bool(seepage_force)
        if pore_pressure is not None and seepage_force:
            # staged: the water pressure acts in the cells built only
            f_int -= (pore_pressure if self._ghost is None else self.built_cells * pore_pressure) * ufl.div(v) * dx
        f_ext = []
        self.body_force = self._body_force(body_force)
        if self.body_force is not None:
            weight = self.body_force if self._ghost is None else self.weight_factor * self.body_force
            f_ext.append(ufl.dot(weight, v) * dx)
        n = ufl.FacetNormal(mesh)
        self._neumann = []  # (bc, Constant)
        for bc in self.bcs:
            if bc.kind == "pressure":
                const = dolfinx.fem.Constant(mesh, PETSc.ScalarType(0.0))
                f_ext.append(-const * ufl.dot(n, v) * ds(domain.facet_id(bc.boundary)))
            elif bc.kind == "traction":
                const = dolfinx.fem.Constant(mesh, np.zeros(self.gdim, dtype=PETSc.ScalarType))
                f_ext.append(ufl.dot(const, v) * ds(domain.facet_id(bc.boundary)))
            elif bc.kind == "water":  # the water's total stress on the face: -p n, p = gamma_w (level - z)+
                const = dolfinx.fem.Constant(mesh, PETSc.ScalarType(0.0))
                depth = ufl.max_value(const - domain.elevation(), 0.0)
                f_ext.append(-bc.unit_weight * depth * ufl.dot(n, v) * ds(domain.facet_id(bc.boundary)))
            else:
                continue
            self._neumann.append((bc, const))
        self._F_int = dolfinx.fem.form(f_int)
        self._F_ext = dolfinx.fem.form(sum(f_ext[1:], f_ext[0])) if f_ext else None
        self._J = dolfinx.fem.form(ufl.dot(ufl.dot(self.tangent_q, eps_mandel(du, self.gdim)), eps_v) * dxq)

        # ---- Dirichlet conditions
        self._dirichlet = []  # (bc, Constant, [DirichletBC])
        constrained = []
        for bc in self.bcs:
            if bc.kind in DIRICHLET_KINDS:
                const, objs, dofs = self._build_dirichlet(bc)
                self._dirichlet.append((bc, const, objs))
                constrained.append(dofs)
        self._bcs = [obj for _, _, objs in self._dirichlet for obj in objs]
        constrained = np.unique(np.concatenate(constrained)) if constrained else np.zeros(0, dtype=np.int32)
        self._check_rigid_modes(constrained)
        n_owned_dofs = self.V.dofmap.index_map.size_local * self.V.dofmap.index_map_bs
        self._free = np.ones(n_owned_dofs, dtype=bool)
        self._free[constrained[constrained < n_owned_dofs]] = False

        # ---- linear algebra, created once
        self.A = dolfinx.fem.petsc.create_matrix(self._J)
        self._b_int = dolfinx.fem.petsc.create_vector(self._F_int)
        self._b_ext = self._b_int.duplicate() if self._F_ext is not None else None
        self._b = self._b_int.duplicate()
        self._lift = self._b_int.duplicate()
        self._du = dolfinx.fem.Function(self.V)
        self._x_previous = compat.petsc_vector(self.u).duplicate()
        self._near_nullspace = None
        self.linear_iteration_history = []  # Krylov iterations of every linear solve
        self.solver = solver
        self.pc_reuse, self.krylov_guess = pc_reuse, bool(krylov_guess)
        self.preconditioner_setups = 0  # AMG hierarchies built ("gmres"; factorisations for "lu")
        self._pc_reference_iterations = None  # Krylov iterations per decade after the last set-up
        self._pc_fresh, self._pc_excess = (0.0, 0), 0.0  # (seconds, iterations) of that solve; lag cost
        self._pc_stale = True  # build a new hierarchy at the next linear solve
        self._corrections, self._previous_corrections = [], []  # Newton corrections: Krylov guesses
        self._misfit, self._misfit_share = None, 0.0  # equilibrate(): the initial out-of-balance force
        self._Jg = None
        self.ksp = self._make_solver(solver, amg, petsc_options)
        self.set_time(0.0)

    # ------------------------------------------------------------ set-up helpers
    def _require(self, ok: bool, message: str) -> None:
        """Raise SuffemInputError on every rank when ``ok`` fails on any (local data differ per
        rank; one rank raising alone would leave the others waiting in a collective)."""
        messages = self.comm.allgather(None if ok else message)
        bad = [m for m in messages if m is not None]
        if bad:
            raise SuffemInputError(bad[0])

    def _check_e_fc(self, e_pts, fc_pts) -> None:
        self._require(bool(np.all(np.isfinite(e_pts)) and np.all(e_pts > 0.0)),
                      "mechanics e: void ratio must be finite and > 0 in every cell")
        self._require(bool(np.all(np.isfinite(fc_pts)) and np.all((fc_pts >= 0.0) & (fc_pts < 1.0))),
                      "mechanics fc: fines content must be finite and in [0, 1) in every cell")

    def _point_zones(self, par) -> list:
        """[(CriticalStateParameters, point indices or None for all)] from ``par``."""
        if isinstance(par, CriticalStateParameters):
            return [(par, None)]
        zone_of_cell = np.full(self.n_cells, -1)
        try:
            for k, (zone_par, cells) in enumerate(par):
                if not isinstance(zone_par, CriticalStateParameters):
                    raise TypeError
                zone_of_cell[np.asarray(cells, dtype=np.int64)] = k
        except (TypeError, ValueError, IndexError):
            raise SuffemInputError("mechanics par: must be CriticalStateParameters or a list of "
                                   "(CriticalStateParameters, local cells in DG0 order)") from None
        self._require(bool(np.all(zone_of_cell >= 0)),
                      f"mechanics par: {int(np.count_nonzero(zone_of_cell < 0))} local cells belong to no zone")
        zone_of_point = self._per_point("zone", zone_of_cell).astype(int)
        return [(zone_par, np.nonzero(zone_of_point == k)[0]) for k, (zone_par, _) in enumerate(par)]

    def _by_zone(self, law, state, *arrays):
        """law(par, state, *arrays) for each zone's points, merged back into point order.

        ``state`` (a MaterialState or None) and ``arrays`` are over all points; the result may
        be an array over the points or a (named) tuple of them."""
        if len(self._zones) == 1:
            return law(self._zones[0][0], state, *arrays)
        pieces = [law(par, None if state is None else MaterialState(*(f[pts] for f in state)),
                      *(a[pts] for a in arrays)) for par, pts in self._zones]
        return _merge_by_points(pieces, [pts for _, pts in self._zones], self.n_points)

    def _point_dofs(self, Q):
        dofs = compat.cell_dofs(Q).reshape(-1)
        return None if np.array_equal(dofs, np.arange(dofs.size)) else dofs

    def _per_point(self, name, value) -> np.ndarray:
        try:
            array = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            array = np.full(1, np.nan)
        if array.ndim == 0:
            return np.full(self.n_points, float(array))
        self._require(array.shape == (self.n_cells,),
                      f"mechanics {name}: must be a number or one value per local cell ({self.n_cells} "
                      f"on rank {self.comm.rank}, owned and ghost, DG0 dof order); got shape {array.shape}")
        return np.repeat(array[self._dg0], self.n_qp)

    def point_coordinates(self) -> np.ndarray:
        """Physical coordinates (N, gdim) of the quadrature points, cell-major [m]."""
        expr = dolfinx.fem.Expression(ufl.SpatialCoordinate(self.mesh), self.points)
        values = compat.evaluate_expression(expr, self.mesh, np.arange(self.n_cells, dtype=np.int32))
        return values.reshape(self.n_points, self.gdim)

    def _initial_stress(self, initial_stress) -> np.ndarray:
        error = None
        try:
            raw = initial_stress(self.point_coordinates()) if callable(initial_stress) else initial_stress
            sigma = np.asarray(raw, dtype=float)
        except (TypeError, ValueError) as err:
            what = "the callable failed" if callable(initial_stress) else "not numbers"
            error, sigma = f"mechanics initial_stress: {what}: {err}", np.zeros((self.n_points, MANDEL))
        self._require(error is None, error or "")
        if sigma.shape == (MANDEL,):
            sigma = np.broadcast_to(sigma, (self.n_points, MANDEL))
        self._require(sigma.shape == (self.n_points, MANDEL),
                      f"mechanics initial_stress: must be a Mandel 6-vector [Pa] (tension positive) or, from "
                      f"a callable of the point coordinates (N, {self.gdim}), (N, 6) (got shape {sigma.shape} "
                      f"for N = {self.n_points})")
        self._require(bool(np.all(np.isfinite(sigma))), "mechanics initial_stress: must be finite")
        return np.array(sigma)

    def _admissible_state(self, sigma0, e_pts, fc_pts) -> MaterialState:
        """The initial state with eps_d^p on the yield surface of sigma0 (Eq. 18)."""
        state = MaterialState(sigma=sigma0, eps_dp=np.zeros(self.n_points), e=e_pts, fc=fc_pts,
                              eps_p=np.zeros((self.n_points, MANDEL)))
        p, q, _ = invariants(sigma0)
        p = p + self._attraction  # what the model sees (the set's attraction, 0 by default)
        self._require(bool(np.all(p > 0.0)),
                      f"mechanics initial_stress: the mean effective stress p' must be > 0 at every point "
                      f"(tension positive Mandel: trace < 0); min p' = {p.min() if p.size else 0.0:.6g} Pa")
        _, _, k_p, M_p, _ = self._moduli(state)
        eta = q / p
        k = int(np.argmax(eta / M_p)) if p.size else None
        example = "" if k is None else f" (e.g. q/p' = {eta[k]:.4g} >= M_p = {M_p[k]:.4g})"
        self._require(bool(np.all(eta < M_p)),
                      f"mechanics initial_stress: q/p' reaches the peak ratio M_p at {int(np.sum(eta >= M_p))} "
                      f"points{example}: not an admissible state")
        eps_dp = np.where(q > 0.0, plastic_shear_strain_at(np.maximum(eta, 0.0), M_p, k_p), 0.0)
        return state._replace(eps_dp=eps_dp)

    def _body_force(self, body_force):
        if body_force is None:
            return None
        if isinstance(body_force, (list, tuple, np.ndarray)) and all(_is_number(x) for x in np.ravel(body_force)):
            values = np.asarray(body_force, dtype=float)
            if values.shape != (self.gdim,):
                raise SuffemInputError(f"mechanics body_force: must be a vector of {self.gdim} numbers "
                                       f"[N/m3] (got {body_force!r})")
            return dolfinx.fem.Constant(self.mesh, values.astype(PETSc.ScalarType))
        shape = getattr(body_force, "ufl_shape", None)
        if shape != (self.gdim,):
            raise SuffemInputError(f"mechanics body_force: must be a vector of {self.gdim} numbers or a UFL "
                                   f"vector [N/m3] (got {body_force!r})")
        return body_force

    def _group_nodes(self, bc):
        """The group's dofs on this rank, one array per axis (unrolled indices into u.x.array)."""
        fdim = self.domain.tdim - 1
        facets = self.domain.facets(bc.boundary)
        dofs = [np.asarray(dolfinx.fem.locate_dofs_topological(self.V.sub(i), fdim, facets), dtype=np.int32)
                for i in range(self.gdim)]
        return dofs

    def _domain_size(self):
        x = self.mesh.geometry.x[:, : self.gdim]
        lo, hi = np.empty(self.gdim), np.empty(self.gdim)
        self.comm.Allreduce(x.min(axis=0) if x.size else np.full(self.gdim, np.inf), lo, op=MPI.MIN)
        self.comm.Allreduce(x.max(axis=0) if x.size else np.full(self.gdim, -np.inf), hi, op=MPI.MAX)
        return lo, hi, float(np.linalg.norm(hi - lo))

    def _build_dirichlet(self, bc):
        bs = self.V.dofmap.index_map_bs
        X = self.V.tabulate_dof_coordinates()[:, : self.gdim]
        dofs = self._group_nodes(bc)
        n_global = self.comm.allreduce(int(dofs[0].size), op=MPI.SUM)
        if n_global == 0:
            _fail(bc, "the facet group has no facets on this mesh")
        lo, hi, size = self._domain_size()
        if bc.point is not None:
            # the group's node nearest the point, chosen once for all ranks (by its coordinates)
            point = np.asarray(bc.point, dtype=float).ravel()
            nodes = dofs[0] // bs
            dist = np.linalg.norm(X[nodes] - point, axis=1) if nodes.size else np.zeros(0)
            best = (float(dist.min()), X[nodes[np.argmin(dist)]].tolist()) if nodes.size else (math.inf, None)
            everyone = self.comm.allgather(best)
            chosen = np.asarray(min(everyone, key=lambda item: item[0])[1])
            for i in range(self.gdim):
                near = np.linalg.norm(X[dofs[i] // bs] - chosen, axis=1) <= 1e-10 * size
                dofs[i] = dofs[i][near]
        axes = range(self.gdim) if bc.kind == "fixed" else (bc.axis,)
        if bc.kind == "roller" and bc.point is None:
            coord = X[dofs[bc.axis] // bs, bc.axis]
            c_lo = self.comm.allreduce(coord.min() if coord.size else math.inf, op=MPI.MIN)
            c_hi = self.comm.allreduce(coord.max() if coord.size else -math.inf, op=MPI.MAX)
            if c_hi - c_lo > PLANE_TOLERANCE * size:
                _fail(bc, f"a roller needs a plane normal to axis {bc.axis}, but the group spans "
                          f"x{bc.axis} in [{c_lo:.6g}, {c_hi:.6g}] m; give the axis normal to the group, or "
                          f"use 'displacement'/'fixed'")
        const = dolfinx.fem.Constant(self.mesh, PETSc.ScalarType(0.0))
        objs = [dolfinx.fem.dirichletbc(const, dofs[i], self.V.sub(i)) for i in axes]
        return const, objs, np.concatenate([dofs[i] for i in axes])

    def _rigid_modes(self, dofs, lo, hi, size):
        """Values (len(dofs), n_modes) of the rigid-body modes at the unrolled dofs (unit scale)."""
        bs = self.V.dofmap.index_map_bs
        X = self.V.tabulate_dof_coordinates()[:, : self.gdim]
        node, comp = dofs // bs, dofs % bs
        x = (X[node] - 0.5 * (lo + hi)) / size
        planes = ((0, 1),) if self.gdim == 2 else ((0, 1), (0, 2), (1, 2))
        modes = [(comp == k).astype(float) for k in range(self.gdim)]
        for i, j in planes:  # rotation in the (i, j) plane: u_i = -x_j, u_j = x_i
            modes.append(np.where(comp == i, -x[:, j], 0.0) + np.where(comp == j, x[:, i], 0.0))
        return np.stack(modes, axis=1) if dofs.size else np.zeros((0, len(modes)))

    def _check_rigid_modes(self, constrained):
        """Refuse Dirichlet conditions that leave a rigid-body motion free (a singular system)."""
        lo, hi, size = self._domain_size()
        n_owned = self.V.dofmap.index_map.size_local * self.V.dofmap.index_map_bs
        owned = constrained[constrained < n_owned]
        R = self._rigid_modes(owned, lo, hi, size)
        gram = self.comm.allreduce(R.T @ R, op=MPI.SUM)
        values, vectors = np.linalg.eigh(gram)
        free = values <= 1e-10 * max(values.max(), 1.0)
        if free.any():
            names = RIGID_MODE_NAMES[self.gdim]
            # a basic mode is free when most of it lies in the null space of the constraints
            weight = np.linalg.norm(vectors[:, free], axis=1)
            described = [names[k] for k in np.argsort(-weight) if weight[k] > 0.5]
            described = described or [names[int(np.argmax(weight))]]
            raise SuffemInputError(
                f"mechanics boundaries: the 'fixed', 'roller' and 'displacement' conditions leave "
                f"{int(free.sum())} rigid-body motion(s) free ({', '.join(described)}); constrain them, "
                f"e.g. with rollers on symmetry planes or with MechanicsBC(group, 'fixed' or "
                f"'displacement', axis=..., point=(...)) at single nodes")

    def _make_solver(self, solver: str, amg: str, petsc_options=None):
        """The KSP of J du = b.

        "lu": MUMPS where PETSc has it (else PETSc LU on a gathered copy), a new factorisation at
        every Newton iteration. With Debian's reference BLAS MUMPS is slow on 3D P2 problems
        (~130 s per factorisation at 100k dofs; ~23 s with OpenBLAS): use "gmres" for them.

        "gmres": right-preconditioned GMRES(300) to linear_rtol of the true residual (inexact
        Newton), preconditioned by algebraic multigrid of the tangent itself. The matrix has
        block size gdim (DOLFINx sets it for the blocked P2 space), so both AMGs see nodes, and it
        carries the rigid-body near-nullspace. amg "auto" is GAMG where the mesh is 3D, else
        BoomerAMG where PETSc has hypre, else GAMG. Measured on a plastic tangent of the 3D
        cylinder (24k cells, 105k dofs; benchmarks/README.md): smoothed-aggregation GAMG with the
        six rigid-body modes, threshold 0.05 and Chebyshev/Jacobi level smoothing converged in
        115-125 iterations at less than half of BoomerAMG's cost per iteration (BoomerAMG,
        strong threshold 0.5-0.7, HMIS, ext+i: 64-83 iterations, but its scalar coarsening of
        the vector problem makes each one expensive; aggressive coarsening: 143 iterations;
        with nodal coarsening, pc_hypre_boomeramg_nodal_coarsen 6, the set-up had not finished
        after 100 s). Plain GAMG (PETSc's defaults) had stalled in an earlier session on the
        previous, non-extruded mesh; with these options it converged on every plastic step
        measured (threshold 0.01: 122 iterations, 0.05: 115 with a cheaper set-up), while SOR
        level smoothing failed (DIVERGED_PC_FAILED). In 2D BoomerAMG is kept (the earlier
        choice, not re-measured). How often the hierarchy is rebuilt: ``pc_reuse``, see
        :meth:`_linear_solve`. Lagged GAMG with the Krylov guess took 2.4 times less CPU per
        coupled step than the previous default (BoomerAMG rebuilt for every solve, zero guess).

        amg "lu": GMRES preconditioned by a MUMPS factorisation of an earlier tangent, kept while
        it pays (``pc_reuse``): 1-2 Krylov iterations per Newton iteration on the coarse
        cylinder. Not the default: with Debian's reference BLAS one factorisation of the
        24k-cell cylinder costs minutes (the first coupled step took over 350 s of CPU) and
        about 3 GB; see benchmarks/README.md for it with OpenBLAS.
        """
        self.amg = None
        if solver == "lu":
            defaults = {"ksp_type": "preonly"}
            if has_mumps():
                defaults.update(pc_type="lu", pc_factor_mat_solver_type="mumps")
            else:  # PETSc's own LU, on a gathered copy (works for any matrix type and rank count)
                defaults.update(pc_type="redundant", redundant_pc_type="lu")
        else:
            # right preconditioning: the tolerance applies to the true residual of J du = b
            defaults = {"ksp_type": "gmres", "ksp_gmres_restart": 300, "ksp_pc_side": "right",
                        "ksp_norm_type": "unpreconditioned", "ksp_rtol": self.linear_rtol, "ksp_atol": 0.0,
                        "ksp_max_it": 5000}
            # DOLFINx (0.5 and later) creates the matrix of the blocked space with block size gdim,
            # so GAMG aggregates nodes and the near-nullspace has gdim components per node
            self._near_nullspace = self._rigid_body_nullspace()
            self.A.setNearNullSpace(self._near_nullspace)
            if amg == "auto":
                amg = "gamg" if self.gdim == 3 or not has_hypre() else "hypre"
            self.amg = amg
            if amg == "lu":
                # a lagged LU factorisation (MUMPS where PETSc has it) of an earlier tangent
                defaults.update(pc_type="lu", **({"pc_factor_mat_solver_type": "mumps"} if has_mumps() else {}))
            elif amg == "hypre":
                # BoomerAMG copes with the 2D plastic tangent (nearly isochoric flow, soft in shear)
                defaults.update(pc_type="hypre", pc_hypre_type="boomeramg", pc_hypre_boomeramg_strong_threshold=0.7,
                                pc_hypre_boomeramg_coarsen_type="HMIS", pc_hypre_boomeramg_interp_type="ext+i")
            else:
                # smoothed aggregation with the rigid-body near-nullspace (set on A above)
                defaults.update(pc_type="gamg", pc_gamg_type="agg", pc_gamg_agg_nsmooths=1, pc_gamg_threshold=0.05,
                                mg_levels_ksp_type="chebyshev", mg_levels_pc_type="jacobi",
                                mg_levels_ksp_chebyshev_esteig_steps=10)
        ksp = create_ksp(self.comm, "mechanics", defaults, petsc_options, operator=self.A)
        if solver != "lu":
            ksp.setConvergenceHistory(length=5001, reset=True)  # for the rebuild test of pc_reuse
        self.linear_rtol = ksp.getTolerances()[0]  # petsc_options may have set it
        return ksp

    def _rigid_body_nullspace(self):
        """Orthonormal rigid-body modes as a PETSc near-nullspace (for GAMG)."""
        lo, hi, size = self._domain_size()
        n_local = self.u.x.array.size
        modes = self._rigid_modes(np.arange(n_local, dtype=np.int64), lo, hi, size)
        self._mode_functions = []
        vecs = []
        for k in range(modes.shape[1]):
            f = dolfinx.fem.Function(self.V)
            f.x.array[:] = modes[:, k]
            self._mode_functions.append(f)
            vecs.append(compat.petsc_vector(f))
        for k, vk in enumerate(vecs):  # Gram-Schmidt on the owned values
            for vj in vecs[:k]:
                vk.axpy(-vk.dot(vj), vj)
            vk.normalize()
        return PETSc.NullSpace().create(vectors=vecs, comm=self.comm)

    # ------------------------------------------------------------ point <-> quadrature function
    def _scatter(self, sigma, tangent):
        values = self.sigma_q.x.array.reshape(-1, MANDEL)
        if self._q6_dofs is None:
            values[: self.n_points] = sigma
        else:
            values[self._q6_dofs] = sigma
        if tangent is not None:
            values = self.tangent_q.x.array.reshape(-1, MANDEL * MANDEL)
            flat = tangent.reshape(self.n_points, MANDEL * MANDEL)
            if self._q66_dofs is None:
                values[: self.n_points] = flat
            else:
                values[self._q66_dofs] = flat

    def _strain(self) -> np.ndarray:
        values = compat.evaluate_expression(self._strain_expr, self.mesh,
                                            np.arange(self.n_cells, dtype=np.int32))
        return values.reshape(self.n_points, MANDEL)

    # ------------------------------------------------------------ public interface
    def set_time(self, t: float) -> None:
        """Evaluate the boundary values (pressures, tractions, displacements) at time t [s]."""
        self.t = float(t)
        for bc, const in self._neumann:
            const.value = bc.value_at(self.t)
        for bc, const, _ in self._dirichlet:
            const.value = bc.value_at(self.t)

    def set_void_ratio_and_fines(self, e_cell, fc_cell) -> None:
        """Per-cell (DG0 order) void ratio and fines content, from the next solve on.

        The moduli, M_p and M_pt of a step are frozen at its start from (e, p', fc) of the
        committed state with this e and fc. Erosion that raises e also softens the elastic
        skeleton: at constant stress its elastic volumetric strain p'/K grows by
        p' (1/K(e_ref) - 1/K(e)) (the -p'/K^2 dK term of Eq. 19), e_ref being the void ratio of
        the committed strain. That strain enters the next solves as an eigenstrain, so the
        trial stress relaxes and equilibrium takes it back as a compaction. The deviatoric
        counterpart (q/3G with G(e)) is left out, as in Eqs. 18-19.
        """
        e_pts, fc_pts = self._per_point("e", e_cell), self._per_point("fc", fc_cell)
        self._check_e_fc(e_pts, fc_pts)
        p = invariants(self._state.sigma)[0] + self._attraction

        def compliance(e):  # 1/K(e, p') [1/Pa], zone by zone
            return 1.0 / self._by_zone(lambda par, _, e, p: bulk_modulus(e, p, par), None, e, p)

        compliance_change = compliance(e_pts) - compliance(self._e_reference)
        d_eps_v = -p * compliance_change  # tension positive: a compaction when K falls
        self._eps_softening = (d_eps_v / 3.0)[:, None] * IDENTITY
        self._state = self._state._replace(e=e_pts, fc=fc_pts)
        self._trial = None

    def solve(self) -> NewtonReport:
        """Newton from the committed state to equilibrium at the current time's loads.

        A correction that makes the return mapping fail somewhere, or (once the Dirichlet values
        are met) does not lower the residual by DESCENT times its length, is halved (up to
        MAX_BACKTRACKS times): an overshooting early iterate should not cut the step when the
        solution itself is admissible, and a correction that jumps across the kinks of the
        return mapping should not undo the last one. Near the solution full steps are taken,
        so the convergence stays quadratic where the set of plastic points settles.

        Linear solves of "gmres" (:meth:`_linear_solve`): the AMG hierarchy is rebuilt per
        ``pc_reuse``; GMRES always solves with the current tangent, so a lagged hierarchy costs
        iterations, never accuracy. With ``krylov_guess`` Newton iteration k starts GMRES from
        correction k of the previous solve, scaled by its least-squares factor: the stagger
        iterations repeat nearly the same solve, and successive steps take similar increments.
        """
        tic_all = time.perf_counter()
        sec = {k: 0.0 for k in self.timings}
        self._trial = None
        if self._corrections:  # the last solve's corrections: Krylov guesses for this one's
            self._previous_corrections, self._corrections = self._corrections, []
        self.u.x.array[:] = self._u_committed
        x = compat.petsc_vector(self.u)
        du = compat.petsc_vector(self._du)
        # is a Dirichlet value not yet met? then at least one correction is needed
        with self._lift.localForm() as local:
            local.set(0.0)
        dolfinx.fem.petsc.set_bc(self._lift, self._bcs, x, 1.0)
        bcs_met = self._lift.norm() == 0.0
        residuals, ref, report = [], None, None
        iterations = backtracks = linear_iterations = 0
        restarted = self.solver != "gmres"  # only an iterative solve can lag or guess
        state, tangent, info, n_failed = self._return_map(sec)
        r_free = None  # the residual of the current iterate, once assembled
        while True:
            if n_failed:
                report = NewtonReport(False, iterations, residuals, n_failed,
                                      reason=f"the return mapping failed at {n_failed} points")
                break
            if r_free is None:
                r_free, scale = self._residual_at(state, tangent, sec)
            if ref is None:
                ref = scale if scale > 0.0 else 1.0
            residuals.append(r_free / ref)
            if not np.isfinite(residuals[-1]):
                report = NewtonReport(False, iterations, residuals, reason="the residual is not finite")
                break
            if residuals[-1] <= self.rtol and bcs_met:
                self._trial = (state, self._eps_trial, info)
                self._drained_bulk = self._tangent_bulk_modulus(tangent)
                report = NewtonReport(True, iterations, residuals, reason="converged")
                break
            if iterations >= self.max_iterations:
                report = NewtonReport(False, iterations, residuals,
                                      reason=f"no convergence in {self.max_iterations} iterations")
                break
            if (not restarted and iterations >= STALL_ITERATIONS
                    and residuals[-1] > STALL_REDUCTION * residuals[-1 - STALL_WINDOW]):
                # the inexact Newton stalls (seen once on 2 ranks with a lagged hierarchy and
                # Krylov guesses from a previous solve): go on with a fresh hierarchy and no guesses
                self._previous_corrections, self._pc_stale, restarted = [], True, True

            tic = time.perf_counter()
            self.A.zeroEntries()
            dolfinx.fem.petsc.assemble_matrix(self.A, self._J, bcs=self._bcs)
            self.A.assemble()
            # b = F(u) with lifting of the Dirichlet mismatch: J du = b, u <- u - du meets them
            with self._lift.localForm() as local:
                local.set(0.0)
            dolfinx.fem.petsc.apply_lifting(self._lift, [self._J], [self._bcs], [x], -1.0)
            self._lift.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
            self._b.axpy(1.0, self._lift)
            dolfinx.fem.petsc.set_bc(self._b, self._bcs, x, -1.0)
            sec["assembly"] += time.perf_counter() - tic

            tic = time.perf_counter()
            # no need to solve J du = b far below the Newton tolerance (the last iterations)
            reason, its, finite = self._linear_solve(du, iterations, atol=1e-2 * self.rtol * ref)
            sec["solve"] += time.perf_counter() - tic
            linear_iterations += its
            self.linear_iteration_history.append(its)
            iterations += 1
            if reason < 0 or not finite:
                report = NewtonReport(False, iterations, residuals,
                                      reason=f"the linear solver failed (PETSc reason {reason})")
                break
            # the Dirichlet rows of J du = b are identity rows, solved by GMRES only to its
            # tolerance: set them exactly, or u misses the values by the linear error and the
            # lifting hides the residual that mismatch leaves (seen on 2 ranks: GMRES 'converged'
            # at 0 iterations while the Newton residual stayed above rtol)
            dolfinx.fem.petsc.set_bc(du, self._bcs, x, -1.0)
            x.copy(self._x_previous)
            # with the Dirichlet values met the free residual measures progress: a correction
            # that does not lower it is halved. Without this, Newton cycled on the kinks of the
            # return mapping, where hundreds of points at neutral loading flip between elastic
            # and plastic (the dam's eroding toe: residuals 3e-10, 3e-8, 3e-10, ...; theory
            # section 8, Newton at neutral loading)
            r_before, descend, r_free, step = r_free, bcs_met, None, 1.0
            for cut in range(MAX_BACKTRACKS + 1):
                x.waxpy(-step, du, self._x_previous)
                self.u.x.scatter_forward()
                state, tangent, info, n_failed = self._return_map(sec)
                if not n_failed:
                    if not descend:
                        break
                    r_free, scale = self._residual_at(state, tangent, sec)
                    if r_free <= (1.0 - DESCENT * step) * r_before or r_free <= self.rtol * ref:
                        break
                if cut < MAX_BACKTRACKS:
                    step *= 0.5
                    backtracks += 1
            # a full correction meets the Dirichlet values; once met, du is 0 there
            bcs_met = bcs_met or step == 1.0
        for k, v in sec.items():
            self.timings[k] += v
        sec["total"] = time.perf_counter() - tic_all
        report.seconds = sec
        report.backtracks = backtracks
        report.linear_iterations = linear_iterations
        return report

    def _residual_at(self, state, tangent, sec):
        """Scatter the points' stress and tangent, then assemble the residual:
        (||F||_free, force scale), as :meth:`_assemble_residual`."""
        tic = time.perf_counter()
        self._scatter(state.sigma, tangent)
        sec["scatter"] += time.perf_counter() - tic
        tic = time.perf_counter()
        residual = self._assemble_residual()
        sec["assembly"] += time.perf_counter() - tic
        return residual

    def _linear_solve(self, du, k: int, atol: float):
        """Solve J du = b (self.A, self._b) at Newton iteration k: (PETSc reason, Krylov
        iterations, du finite on every rank).

        "gmres" with pc_reuse "none" builds a new AMG hierarchy for every solve; "newton" at the
        first iteration of each :meth:`solve` only; "lagged" (the default) keeps it across
        iterations, stagger iterations and steps while it pays: it is rebuilt once the time
        spent in Krylov iterations beyond the rate (iterations per decade of residual reduction)
        of the solve right after the last set-up exceeds the set-up's own cost (the fresh solve
        less its iterations), which adapts the rebuilds to AMG (cheap set-up) and to a lagged LU
        factorisation (amg="lu": expensive set-up, one iteration when fresh); a solve that fails
        with a lagged hierarchy is repeated at once with a new one (so a lagged hierarchy never
        makes a step fail that a fresh one would solve). Timings are the maximum over the ranks,
        so every rank takes the same decision. The plastic tangent changes little from one
        Newton iteration, stagger iteration or step to the next, so most set-ups are saved for
        a few more iterations (see benchmarks/README.md).
        """
        ksp = self.ksp
        ksp.setOperators(self.A)
        if self.solver == "lu":
            ksp.solve(self._b, du)
            self.preconditioner_setups += 1
            finite = self.comm.allreduce(bool(np.all(np.isfinite(du.array_r))), op=MPI.LAND)
            return ksp.getConvergedReason(), ksp.getIterationNumber(), finite
        ksp.setTolerances(rtol=self.linear_rtol, atol=atol, max_it=5000)
        pc = ksp.getPC()
        fresh = self.pc_reuse == "none" or self._pc_stale or (self.pc_reuse == "newton" and k == 0)
        total = 0
        while True:
            pc.setReusePreconditioner(not fresh)
            ksp.setInitialGuessNonzero(self._initial_guess(du, k))
            tic = time.perf_counter()
            ksp.solve(self._b, du)
            elapsed = self.comm.allreduce(time.perf_counter() - tic, op=MPI.MAX)  # one decision everywhere
            reason, its = ksp.getConvergedReason(), ksp.getIterationNumber()
            total += its
            self.preconditioner_setups += int(fresh)
            finite = self.comm.allreduce(bool(np.all(np.isfinite(du.array_r))), op=MPI.LAND)
            if (reason > 0 and finite) or fresh:
                break
            fresh = True  # the lagged hierarchy failed: once more with a new one
        # iterations per decade of residual reduction: a Krylov guess shortens a solve without
        # saying anything about the hierarchy
        history = ksp.getConvergenceHistory()
        decades = (math.log10(history[0] / history[-1]) if len(history) > 1 and history[-1] > 0.0
                   and history[0] > history[-1] else 0.0)
        if fresh:
            # no rate from a solve the Krylov guess had already done: take the next one's
            self._pc_reference_iterations = its / max(decades, 1.0) if its else None
            self._pc_fresh = (elapsed, its)
            self._pc_excess, self._pc_stale = 0.0, False
        elif self._pc_reference_iterations is None:
            self._pc_reference_iterations = its / max(decades, 1.0)
        else:
            # the time the lagged hierarchy has cost so far in iterations beyond the fresh rate,
            # against what a new set-up costs (the fresh solve less its iterations)
            per_iteration = elapsed / max(its, 1)
            setup = max(self._pc_fresh[0] - self._pc_fresh[1] * per_iteration, 0.0)
            self._pc_excess += max(its - self._pc_reference_iterations * max(decades, 1.0), 0.0) * per_iteration
            self._pc_stale = self._pc_excess > setup  # this one converged; rebuild for the next
        if reason > 0 and finite and self.krylov_guess:
            self._corrections.append(du.copy())
        return reason, total, finite

    def _initial_guess(self, du, k: int) -> bool:
        """Put alpha g into du, g the previous solve's correction k and alpha = argmin ||b - alpha
        J g||; True when that lowers the residual below ||b||, else False (GMRES starts from 0)."""
        if not self.krylov_guess or k >= len(self._previous_corrections):
            return False
        g = self._previous_corrections[k]
        if self._Jg is None:
            self._Jg = self._b.duplicate()
        self.A.mult(g, self._Jg)
        gg, bg = self._Jg.dot(self._Jg), self._Jg.dot(self._b)
        if not (gg > 0.0 and bg > 0.0 and math.isfinite(bg / gg)):
            return False
        g.copy(du)
        du.scale(bg / gg)
        return True

    def _return_map(self, sec):
        """Strain of the current u at the points, then the stress update from the committed state."""
        tic = time.perf_counter()
        self._eps_trial = self._strain()
        sec["strain"] += time.perf_counter() - tic
        tic = time.perf_counter()
        d_eps = self._eps_trial - self._eps_committed
        mechanical = d_eps if self._eps_softening is None else d_eps - self._eps_softening
        if self._ghost is None:
            state, tangent, info = self._by_zone(
                lambda par, state, d_eps: stress_update_with_attraction(state, d_eps, par, self.tension_cutoff),
                self._state, mechanical)
        else:
            state, tangent, info = self._staged_update(mechanical)
        # e follows the whole volumetric strain, the softening part included (Eq. 20); not built: kept
        e = self._state.e + (1.0 + self._state.e) * (d_eps[:, 0] + d_eps[:, 1] + d_eps[:, 2])
        state = state._replace(e=e if self._ghost is None else np.where(self._ghost, self._state.e, e))
        sec["return_mapping"] += time.perf_counter() - tic
        self.last_info = info
        n_failed = self.comm.allreduce(int(np.count_nonzero(info.failed[: self.n_owned_points])), op=MPI.SUM)
        return state, tangent, info, n_failed

    def _assemble_residual(self):
        """Assemble F = F_int - F_ext into self._b (owned values); (||F||_free, force scale)."""
        for vec, form in ((self._b_int, self._F_int), (self._b_ext, self._F_ext)):
            if form is None:
                continue
            with vec.localForm() as local:
                local.set(0.0)
            dolfinx.fem.petsc.assemble_vector(vec, form)
            vec.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        if self._b_ext is None:
            self._b_int.copy(self._b)
            scale = self._b_int.norm()
        else:
            self._b.waxpy(-1.0, self._b_ext, self._b_int)
            scale = max(self._b_int.norm(), self._b_ext.norm())
        if self._misfit_share:  # the part of the initial misfit not yet taken (equilibrate)
            self._b.axpy(-self._misfit_share, self._misfit)
        free = self._b.array_r[self._free]
        r = math.sqrt(self.comm.allreduce(float(free @ free), op=MPI.SUM))
        return r, scale

    def commit(self) -> None:
        """Accept the last converged solve: its stress, internal variables, strain and displacement."""
        if self._trial is None:
            raise RuntimeError("mechanics commit: no converged solve since the last commit "
                               "(or e and fc changed since)")
        state, eps, _ = self._trial
        self._state, self._eps_committed = state, eps
        self._e_reference, self._fc_reference = state.e.copy(), state.fc.copy()
        self._drained_bulk_committed = self._drained_bulk
        self._elastic_bulk = None
        self._eps_softening = None
        self._u_committed = self.u.x.array.copy()
        self._trial = None

    # ------------------------------------------------------------ staged construction
    def _staged(self, par, built) -> None:
        """Set up the cells not built yet (``built`` a boolean per cell, DG0 order, or None)."""
        self._ghost = self.built_cells = self.weight_factor = None
        if built is None:
            return
        built = np.asarray(built, dtype=bool)
        self._require(built.shape == (self.n_cells,), f"mechanics built: one value per local cell "
                                                      f"({self.n_cells}, DG0 order); got shape {built.shape}")
        self.built_cells = dolfinx.fem.Function(self.V0, name="built")
        self.weight_factor = dolfinx.fem.Function(self.V0, name="weight_factor")
        self.built_cells.x.array[:] = built
        self.weight_factor.x.array[:] = built
        self._ghost = self._per_point("built", built.astype(float)) < 0.5
        first = self._zones[0][0]
        self._ghost_stiffness = elastic_stiffness(GHOST_STIFFNESS * first.K0, GHOST_STIFFNESS * first.G0)
        # what is not built carries no stress: not the initial stress of the ground it replaces
        sigma = self._state.sigma.copy()
        sigma[self._ghost] = 0.0
        self._state = self._state._replace(sigma=sigma)
        self._elastic_bulk = None
        self._scatter(self._state.sigma, None)

    def build(self, cells, placement_stress: float) -> None:
        """Build the cells marked in ``cells`` (a boolean per cell, DG0 order): from the next solve
        on they carry the critical-state model, unstrained at the current (committed) strain,
        under an isotropic effective stress ``placement_stress`` [Pa] (> 0 without an attraction: a
        cohesionless skeleton has no stiffness at p' = 0), with their initial void ratio, and their weight as
        :meth:`set_weight_factors` ramps it in. Call between steps."""
        new = self._ghost & (self._per_point("build", np.asarray(cells, dtype=float)) > 0.5)
        sigma = self._state.sigma.copy()
        sigma[new] = -placement_stress * np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0])
        zeros = np.zeros_like
        self._state = self._state._replace(
            sigma=sigma, eps_dp=np.where(new, 0.0, self._state.eps_dp), e=np.where(new, self._e_initial, self._state.e),
            eps_p=np.where(new[:, None], zeros(self._state.eps_p), self._state.eps_p))
        self._e_reference = np.where(new, self._e_initial, self._e_reference)
        self._eps_built[new] = self._eps_committed[new]  # its strains count from now
        self._ghost = self._ghost & ~new
        self.built_cells.x.array[:] = np.maximum(self.built_cells.x.array, np.asarray(cells, dtype=float))
        self._drained_bulk = self._drained_bulk_committed = self._elastic_bulk = None
        self._trial = None
        self._scatter(self._state.sigma, None)

    def set_weight_factors(self, factors) -> None:
        """The share of its weight each cell carries (DG0 order, 0 to 1): 1 once built, ramped
        while a lift is placed, 0 before."""
        self.weight_factor.x.array[:] = factors

    def _staged_update(self, mechanical):
        """The stress update of the built points; the points not built are a linear material of
        GHOST_STIFFNESS times the soil's elastic stiffness, their state otherwise kept."""
        built = np.nonzero(~self._ghost)[0]
        state = MaterialState(*(f.copy() for f in self._state))
        state.sigma[self._ghost] += mechanical[self._ghost] @ self._ghost_stiffness.T
        tangent = np.broadcast_to(self._ghost_stiffness, (self.n_points, MANDEL, MANDEL)).copy()
        n = self.n_points
        info = ReturnInfo(plastic=np.zeros(n, bool), failed=np.zeros(n, bool), apex=np.zeros(n, bool),
                          iterations=np.zeros(n, int),
                          dgamma=np.zeros(n), dilatancy=np.zeros(n), M_p=np.ones(n), M_pt=np.ones(n))
        for par, pts in self._zones:
            idx = built if pts is None else np.intersect1d(pts, built, assume_unique=True)
            if idx.size == 0:
                continue
            sub, sub_tangent, sub_info = stress_update_with_attraction(
                MaterialState(*(f[idx] for f in self._state)), mechanical[idx], par, self.tension_cutoff)
            for whole, part in zip(state, sub):
                whole[idx] = part
            tangent[idx] = sub_tangent
            for whole, part in zip(info, sub_info):
                whole[idx] = part
        return state, tangent, info

    def checkpoint_layouts(self) -> dict:
        """The layouts of the mechanics' fields for suffem.fe.checkpoint: the displacement's nodes
        and the quadrature points."""
        from .checkpoint import Layout, space_layout

        return {"displacement": space_layout(self.V),
                "points": Layout(self.point_coordinates(), self.n_owned_points)}

    def checkpoint_fields(self) -> dict:
        """The committed state {name: (layout, values)}: the displacement and, at every
        quadrature point, the stress, the internal variables and the total strain."""
        from .checkpoint import blocked

        state = self._state
        return {"u": ("displacement", blocked(self._u_committed, self.V)), "stress": ("points", state.sigma),
                "plastic_shear_strain": ("points", state.eps_dp), "void_ratio": ("points", state.e),
                "fines_content": ("points", state.fc), "plastic_strain": ("points", state.eps_p),
                "strain": ("points", self._eps_committed),
                "drained_bulk_modulus": ("cells", self.cell_drained_bulk_modulus()),
                **({} if self._ghost is None else {"built": ("cells", self.built_cells.x.array),
                                                   "weight_factor": ("cells", self.weight_factor.x.array),
                                                   "strain_at_building": ("points", self._eps_built)})}

    def load_checkpoint_fields(self, fields: dict) -> None:
        """Set the committed state written by ``checkpoint_fields``."""
        self._state = MaterialState(sigma=fields["stress"], eps_dp=fields["plastic_shear_strain"],
                                    e=fields["void_ratio"], fc=fields["fines_content"], eps_p=fields["plastic_strain"])
        self._eps_committed = np.array(fields["strain"])
        self._e_reference, self._fc_reference = self._state.e.copy(), self._state.fc.copy()
        self._eps_softening = None
        self.u.x.array[:] = np.ravel(fields["u"])
        self._u_committed = self.u.x.array.copy()
        self._trial = None
        self._corrections, self._previous_corrections = [], []
        self._drained_bulk = self._drained_bulk_committed = np.array(fields["drained_bulk_modulus"])
        self._elastic_bulk = None
        if self._ghost is not None:
            self.built_cells.x.array[:] = fields["built"]
            self.weight_factor.x.array[:] = fields["weight_factor"]
            self._ghost = self._per_point("built", self.built_cells.x.array) < 0.5
            self._eps_built = np.array(fields["strain_at_building"])
        self._scatter(self._state.sigma, None)

    def equilibrate(self, increments: int = 1, min_share: float = 1.0 / 256) -> list:
        """A nil step: bring the initial stress into equilibrium with the current loads, then
        set the displacement back to zero and keep the equilibrated stress.

        A K0 (geostatic) stress balances the self-weight only under a level ground of uniform
        layers; under slopes, around openings and where p' is floored it does not, and the
        first step would carry that misfit as a deformation that erosion did not cause. This is
        the equilibrium step of the K0 procedure of geotechnical practice. The misfit
        R0 = F_int(sigma0) - F_ext is taken in ``increments`` equal shares (F - (1 - s) R0 = 0
        for s up to 1), a share that fails halved down to ``min_share``: a far-from-balanced
        state (a slope) is then released gradually, as in gravity loading. The void ratio stays
        the initial one: the correction is not a compaction. Returns the NewtonReports; raises
        SuffemInputError when no equilibrium is found (the ground would fail under its own
        weight, or the supports let it move)."""
        e_initial = self._state.e.copy()
        self._assemble_residual()
        self._misfit = self._b.copy()
        taken, share, reports = 0.0, 1.0 / max(int(increments), 1), []
        while taken < 1.0 - 1e-12:
            share = min(share, 1.0 - taken)
            self._misfit_share = 1.0 - taken - share
            report = self.solve()
            reports.append(report)
            if report.converged:
                self.commit()
                taken += share
                continue
            self.restore()
            share *= 0.5
            if share < min_share:
                self._misfit_share = 0.0
                raise SuffemInputError(
                    f"mechanics: the initial stress cannot be brought into equilibrium with the loads "
                    f"({report.reason}{self._failed_points_text()}, {100 * taken:.1f} % of the misfit "
                    f"released); the ground fails under its own weight, or the supports let it move freely")
        self._misfit_share = 0.0
        self._state = self._state._replace(e=e_initial)
        self._elastic_bulk = None
        self._e_reference, self._fc_reference = e_initial.copy(), self._state.fc.copy()
        self._eps_committed = np.zeros_like(self._eps_committed)
        self.u.x.array[:] = 0.0
        self._u_committed = self.u.x.array.copy()
        self._corrections, self._previous_corrections = [], []
        return reports

    def _failed_points_text(self) -> str:
        """' (e.g. at (x, y) m)': a point whose last return mapping failed, for messages."""
        info = self.last_info
        owned = np.nonzero(info.failed[: self.n_owned_points])[0] if info is not None else np.zeros(0, int)
        local = self.point_coordinates()[owned[:1]].tolist() if owned.size else []
        found = [x for xs in self.comm.allgather(local) for x in xs]
        return f" e.g. at ({', '.join(f'{v:.3g}' for v in found[0])}) m" if found else ""

    def restore(self) -> None:
        """Reject the last solve: back to the committed displacement, stress, void ratio and
        fines content (set_void_ratio_and_fines changed the last two for the step)."""
        self._trial = None
        self._state = self._state._replace(e=self._e_reference.copy(), fc=self._fc_reference.copy())
        self._drained_bulk = self._drained_bulk_committed
        self._eps_softening = None
        self.u.x.array[:] = self._u_committed
        self._scatter(self._state.sigma, None)

    @property
    def stress_state(self) -> MaterialState:
        """The committed state at the N points (cell-major; owned cells first)."""
        return self._state

    @property
    def strain(self) -> np.ndarray:
        """Committed total strain (N, 6), tension-positive Mandel, from u = 0 [-]."""
        return self._eps_committed

    def _cell_mean(self, values) -> np.ndarray:
        """Quadrature-weighted mean over each cell's points, (n_cells, ...) in cell order."""
        w = self.weights / self.weights.sum()
        shaped = values.reshape((self.n_cells, self.n_qp) + values.shape[1:])
        return np.tensordot(w, shaped, axes=([0], [1]))

    def _to_dg0(self, cell_values) -> np.ndarray:
        out = np.empty_like(cell_values)
        out[self._dg0] = cell_values
        return out

    def _latest(self):
        """(state, strain) of the last converged solve, else the committed ones."""
        if self._trial is not None:
            return self._trial[0], self._trial[1]
        return self._state, self._eps_committed

    def cell_invariants(self):
        """(p', q) per cell [Pa], DG0 order: invariants of the cell-mean stress of the last
        converged solve (the committed stress after commit, restore or a failed solve)."""
        p, q, _ = invariants(self.cell_effective_stress())
        return p, q

    def cell_effective_stress(self) -> np.ndarray:
        """sigma' per cell (n_cells, 6) [Pa], tension-positive Mandel, DG0 order: the cell mean
        of the last converged solve (the committed stress after commit, restore or a failed solve)."""
        return self._to_dg0(self._cell_mean(self._latest()[0].sigma))

    def cell_volumetric_strain(self) -> np.ndarray:
        """tr(eps) per cell (tension positive, cell mean, from u = 0 or from when the cell was
        built; 0 where it is not built yet) of the last converged solve, else the committed one;
        DG0 order [-]."""
        eps = self._latest()[1] - self._eps_built
        if self._ghost is not None:
            eps = np.where(self._ghost[:, None], 0.0, eps)
        eps = self._cell_mean(eps)
        return self._to_dg0(eps[:, 0] + eps[:, 1] + eps[:, 2])

    def cell_drained_bulk_modulus(self) -> np.ndarray:
        """The drained bulk modulus K_dr per cell [Pa], DG0 order, for the fixed-stress split of
        the coupling (theory section 8, "The flow-mechanics split"): the volumetric part of the
        consistent tangent of the last converged solve in the mesh's d dimensions,
        (1/d^2) sum_{i,j<d} D_ij (K + 2G (1/d - 1/3) for an elastic point: K in 3D, K + G/3 in
        plane strain), cell mean; before any solve the elastic one of the committed state. A
        softening point's tangent may vanish: floored at 1e-3 of the elastic value."""
        if self._drained_bulk is not None:
            return self._drained_bulk
        return self._to_dg0(self._cell_mean(self._elastic_drained_bulk()))

    def _elastic_drained_bulk(self) -> np.ndarray:
        """K + 2G (1/d - 1/3) at the points, of the committed state [Pa]: computed once per
        committed state (not at every converged solve, where it only floors the tangent's)."""
        if self._elastic_bulk is None:
            K, G, *_ = self._moduli(self._state)
            self._elastic_bulk = K + 2.0 * G * (1.0 / self.gdim - 1.0 / 3.0)
        return self._elastic_bulk

    def _moduli(self, state):
        """(K, G, k_p, M_p, M_pt) of ``state`` at the points, zone by zone, as the model sees it
        (at p' + the zone's attraction)."""
        return self._by_zone(lambda par, state: step_moduli(shifted(state, par.attraction), par), state)

    def _tangent_bulk_modulus(self, tangent) -> np.ndarray:
        """Per cell (DG0 order) the volumetric part of a consistent tangent (N, 6, 6) [Pa]."""
        d = self.gdim
        points = np.maximum(tangent[:, :d, :d].sum(axis=(1, 2)) / d**2, 1e-3 * self._elastic_drained_bulk())
        return self._to_dg0(self._cell_mean(points))

    def cell_void_ratio(self) -> np.ndarray:
        """Cell mean of the void ratio of the last converged solve, else the committed one; DG0 order [-]."""
        return self._to_dg0(self._cell_mean(self._latest()[0].e))
