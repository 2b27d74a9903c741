"""A mesh with named boundary and zone tags, and the checks that they exist.

Facet groups carry names ("bottom", "upstream_face", ...) so that boundary
conditions and outputs refer to names, never to raw integers. A scene asking
for a group the mesh lacks stops before anything is assembled.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import dolfinx
import dolfinx.mesh
import numpy as np
import ufl
from mpi4py import MPI

from ..errors import SuffemInputError
from . import compat


@dataclass
class Domain:
    mesh: dolfinx.mesh.Mesh
    facet_tags: object  # dolfinx MeshTags on facets
    facet_names: dict[str, int]
    cell_tags: object = None
    cell_names: dict[str, int] = field(default_factory=dict)

    @property
    def comm(self):
        return self.mesh.comm

    @property
    def gdim(self) -> int:
        return self.mesh.geometry.dim

    @property
    def tdim(self) -> int:
        return self.mesh.topology.dim

    def elevation(self):
        """The vertical coordinate z (the last coordinate; y in 2D) as a UFL expression [m]."""
        return ufl.SpatialCoordinate(self.mesh)[self.gdim - 1]

    def gravity_vector(self, g: float):
        """Gravitational acceleration pointing down the last axis [m/s2]."""
        return ufl.as_vector([0.0] * (self.gdim - 1) + [-g])

    def ds(self):
        return ufl.Measure("ds", domain=self.mesh, subdomain_data=self.facet_tags)

    def dx(self):
        return ufl.Measure("dx", domain=self.mesh, subdomain_data=self.cell_tags)

    def facet_id(self, name: str) -> int:
        if name not in self.facet_names:
            raise SuffemInputError(
                f"boundary {name!r}: the mesh has no such facet group; "
                f"allowed: {', '.join(sorted(self.facet_names)) or '(none)'}"
            )
        return self.facet_names[name]

    def require_facet_groups(self, names) -> None:
        for name in names:
            self.facet_id(name)

    def facets(self, name: str) -> np.ndarray:
        """Local indices of the facets of group ``name``."""
        return self.facet_tags.find(self.facet_id(name))

    def cell_id(self, name: str) -> int:
        if name not in self.cell_names:
            raise SuffemInputError(
                f"zone {name!r}: the mesh has no such cell group; "
                f"allowed: {', '.join(sorted(self.cell_names)) or '(none: the mesh names no zones)'}"
            )
        return self.cell_names[name]

    def cell_zones(self, V0, names) -> np.ndarray:
        """Index into ``names`` of the cell group of every local cell (owned and ghost), in the
        DG0 space V0's dof order; -1 for a cell in none of them."""
        ids = [self.cell_id(name) for name in names]
        marker = dolfinx.fem.Function(V0)
        marker.x.array[:] = -1.0
        dofs = compat.cell_dofs(V0)[:, 0]
        for k, tag in enumerate(ids):
            cells = self.cell_tags.indices[self.cell_tags.values == tag]
            marker.x.array[dofs[cells]] = k
        marker.x.scatter_forward()  # ghosts take their owner's zone
        return np.rint(marker.x.array).astype(int)

    def cell_volumes(self, V0) -> np.ndarray:
        """|K| of every local cell (owned and ghost), in the DG0 space V0's dof order [m^d]."""
        w = ufl.TestFunction(V0)
        vec = dolfinx.fem.petsc.assemble_vector(dolfinx.fem.form(w * ufl.dx(domain=self.mesh)))
        vec.ghostUpdate(addv=_petsc().InsertMode.ADD, mode=_petsc().ScatterMode.REVERSE)
        vec.ghostUpdate(addv=_petsc().InsertMode.INSERT, mode=_petsc().ScatterMode.FORWARD)
        with vec.localForm() as local:
            return local.array.copy()


def _petsc():
    from petsc4py import PETSc

    return PETSc


def _tag_boundary(mesh, markers: dict[str, callable]):
    """Facet tags from {name: predicate(x)}; the first matching name wins on shared facets."""
    tdim = mesh.topology.dim
    mesh.topology.create_connectivity(tdim - 1, tdim)
    indices, values, names = [], [], {}
    taken = np.zeros(0, dtype=np.int32)
    for tag, (name, predicate) in enumerate(markers.items(), start=1):
        facets = dolfinx.mesh.locate_entities_boundary(mesh, tdim - 1, predicate)
        facets = np.setdiff1d(facets, taken)
        taken = np.union1d(taken, facets)
        indices.append(facets)
        values.append(np.full(facets.size, tag, dtype=np.int32))
        names[name] = tag
    indices = np.concatenate(indices).astype(np.int32)
    values = np.concatenate(values)
    order = np.argsort(indices)
    return dolfinx.mesh.meshtags(mesh, tdim - 1, indices[order], values[order]), names


def rectangle(width: float, height: float, nx: int, ny: int, comm=MPI.COMM_WORLD,
              diagonal: str = "right", groups: dict | None = None) -> Domain:
    """A 2D rectangle [0, width] x [0, height] with groups left, right, bottom, top (y up).

    ``groups`` adds named boundary pieces {name: predicate(x)}; they take
    precedence over the four sides (e.g. a drain on part of the bottom).
    """
    mesh = dolfinx.mesh.create_rectangle(
        comm, [np.array([0.0, 0.0]), np.array([width, height])], [nx, ny],
        dolfinx.mesh.CellType.triangle,
        diagonal=getattr(dolfinx.mesh.DiagonalType, diagonal),
    )
    eps = 1e-10 * max(width, height)
    tags, names = _tag_boundary(mesh, {
        **(groups or {}),
        "bottom": lambda x: np.isclose(x[1], 0.0, atol=eps),
        "top": lambda x: np.isclose(x[1], height, atol=eps),
        "left": lambda x: np.isclose(x[0], 0.0, atol=eps),
        "right": lambda x: np.isclose(x[0], width, atol=eps),
    })
    return Domain(mesh, tags, names)


def box(lx: float, ly: float, lz: float, nx: int, ny: int, nz: int, comm=MPI.COMM_WORLD) -> Domain:
    """A 3D box with groups bottom, top (z), and sides."""
    mesh = dolfinx.mesh.create_box(
        comm, [np.zeros(3), np.array([lx, ly, lz])], [nx, ny, nz], dolfinx.mesh.CellType.tetrahedron
    )
    eps = 1e-10 * max(lx, ly, lz)
    tags, names = _tag_boundary(mesh, {
        "bottom": lambda x: np.isclose(x[2], 0.0, atol=eps),
        "top": lambda x: np.isclose(x[2], lz, atol=eps),
        "sides": lambda x: np.ones(x.shape[1], dtype=bool),
    })
    return Domain(mesh, tags, names)


def cube(length: float, n: int, comm=MPI.COMM_WORLD) -> Domain:
    """The cube [0, length]^3 in n^3 x 6 tetrahedra with one group per face: x0, x1, y0, y1,
    z0, z1 (a triaxial or oedometer sample with symmetry planes on x0, y0, z0)."""
    mesh = dolfinx.mesh.create_box(comm, [np.zeros(3), np.full(3, length)], [n, n, n],
                                   dolfinx.mesh.CellType.tetrahedron)
    groups = {}
    for i, axis in enumerate("xyz"):
        groups[axis + "0"] = (lambda i: lambda x: np.isclose(x[i], 0.0))(i)
        groups[axis + "1"] = (lambda i: lambda x: np.isclose(x[i], length))(i)
    tags, names = _tag_boundary(mesh, groups)
    return Domain(mesh, tags, names)


def from_gmsh_file(path: str, comm=MPI.COMM_WORLD, gdim: int | None = None) -> Domain:
    """A Domain from a .msh file with named physical groups (read on rank 0, then distributed).

    Groups of the mesh's dimension are zones, of one dimension less boundaries; a group without
    a name is known by its number. A file gmsh cannot read, or without groups of both kinds, is
    refused with a SuffemInputError on every rank."""
    info = _msh_groups(path) if comm.rank == 0 else None
    info = comm.bcast(info, root=0)
    if isinstance(info, str):
        raise SuffemInputError(info)
    top, names = info
    mesh, cell_tags, facet_tags = compat.read_msh(path, comm, 0, gdim=gdim or top)
    return Domain(mesh, facet_tags, names.get(top - 1, {}), cell_tags, names.get(top, {}))


def _msh_groups(path) -> tuple | str:
    """(dimension, {dim: {name: tag}}) of a .msh file's physical groups, or what is wrong with it."""
    import gmsh

    from ..geometry import open_msh

    gmsh.initialize()
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        try:
            open_msh(gmsh, path)
        except SuffemInputError as err:
            return str(err)
        groups = gmsh.model.getPhysicalGroups()
        dimension = gmsh.model.getDimension()
        names = {}
        for d, tag in groups:
            names.setdefault(d, {})[gmsh.model.getPhysicalName(d, tag) or str(tag)] = tag
    finally:
        gmsh.finalize()
    top = max(names, default=0)
    if not names:
        return f"mesh {path}: no physical groups; name the zones and boundaries in gmsh (Physical Surface, Curve...)"
    if top < dimension:
        return (f"mesh {path}: a {dimension}D mesh whose physical groups are all of dimension {top} or less; "
                f"name its {'volumes' if dimension == 3 else 'surfaces'} too (one Physical group, even for a single zone)")
    if not names.get(top - 1):
        return f"mesh {path}: no physical groups on the boundary (dimension {top - 1}); name the boundaries in gmsh"
    return top, names
