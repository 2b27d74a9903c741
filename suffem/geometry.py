"""Meshes built with the gmsh Python API, with named physical groups.

Each generator takes its dimensions [m] and mesh sizes [m], builds the model on
rank 0 and returns a :class:`suffem.fe.domain.Domain` (distributed over the
communicator), or writes a .msh file.
"""
from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path

from .errors import SuffemInputError


_STATE = {"initialized": False}


@contextmanager
def _gmsh_session(name: str):
    import gmsh

    # gmsh.isInitialized is missing before gmsh 4.9 (Debian 12 has 4.8)
    started = not (gmsh.isInitialized() if hasattr(gmsh, "isInitialized") else _STATE["initialized"])
    if started:
        _STATE["initialized"] = True
        gmsh.initialize()
    gmsh.option.setNumber("General.Terminal", 0)
    gmsh.model.add(name)
    try:
        yield gmsh
    finally:
        gmsh.model.remove()
        if started:
            gmsh.finalize()
            _STATE["initialized"] = False


def _positive(**values):
    for name, value in values.items():
        if not value > 0:
            raise SuffemInputError(f"mesh.{name}: must be > 0 m (got {value!r})")


def build_cylinder(gmsh, height: float, diameter: float, size: float) -> dict:
    """A vertical cylinder on z = 0 with groups bottom, top, lateral and the volume 'sample'.

    The disk is meshed with triangles of ``size`` and extruded in layers of about ``size``
    into tetrahedra. Why extruded: every lateral facet is then vertical, so a cell pressure
    on the faceted mantle pushes only horizontally and the homogeneous triaxial state is an
    exact solution of the discrete problem, as it is of the real sample. A free tetrahedral
    mesh tilts its mantle facets, and on coarse meshes the stress varies by 10 % or more.
    """
    _positive(height=height, diameter=diameter, size=size)
    radius = diameter / 2.0
    disk = gmsh.model.occ.addDisk(0.0, 0.0, 0.0, radius, radius)
    layers = max(1, int(round(height / size)))
    extruded = gmsh.model.occ.extrude([(2, disk)], 0.0, 0.0, height, numElements=[layers], recombine=False)
    gmsh.model.occ.synchronize()
    volume = next(tag for dim, tag in extruded if dim == 3)
    groups = {"bottom": [], "top": [], "lateral": []}
    for dim, tag in gmsh.model.getBoundary([(3, volume)], oriented=False):
        z = gmsh.model.occ.getCenterOfMass(dim, tag)[2]
        key = "bottom" if abs(z) < 1e-9 * height else "top" if abs(z - height) < 1e-9 * height else "lateral"
        groups[key].append(tag)
    names = {}
    for k, (name, tags) in enumerate(groups.items(), start=1):
        gmsh.model.addPhysicalGroup(2, tags, k)
        gmsh.model.setPhysicalName(2, k, name)
        names[name] = k
    gmsh.model.addPhysicalGroup(3, [volume], 1)
    gmsh.model.setPhysicalName(3, 1, "sample")
    gmsh.option.setNumber("Mesh.CharacteristicLengthMin", size)
    gmsh.option.setNumber("Mesh.CharacteristicLengthMax", size)
    gmsh.model.mesh.generate(3)
    return {"facets": names, "cells": {"sample": 1}, "gdim": 3}


GENERATORS = {"cylinder": build_cylinder}


def build_domain(name: str, comm=None, **params):
    """Build the generator ``name`` with ``params`` and return a distributed Domain."""
    from mpi4py import MPI

    from .fe import compat
    from .fe.domain import Domain

    comm = comm or MPI.COMM_WORLD
    if name not in GENERATORS:
        raise SuffemInputError(f"mesh: unknown generator {name!r}; allowed: {', '.join(GENERATORS)}")
    with _gmsh_session(name) as gmsh:
        info = GENERATORS[name](gmsh, **params) if comm.rank == 0 else None
        info = comm.bcast(info, root=0)
        mesh, cell_tags, facet_tags = compat.gmsh_model_to_mesh(gmsh.model, comm, 0, gdim=info["gdim"])
    return Domain(mesh, facet_tags, info["facets"], cell_tags, info["cells"])


def write_msh(name: str, path: str | Path, **params) -> Path:
    """Build the generator ``name`` and write it as a .msh file (serial)."""
    if name not in GENERATORS:
        raise SuffemInputError(f"mesh: unknown generator {name!r}; allowed: {', '.join(GENERATORS)}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with _gmsh_session(name) as gmsh:
        GENERATORS[name](gmsh, **params)
        gmsh.write(str(path))
    return path
