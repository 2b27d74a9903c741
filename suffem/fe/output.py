"""Results of a finite-element run: an XDMF time series for ParaView and a CSV of integrals.

The XDMF file holds p_w and head (P1), q_w, phi, fc, m_e, K (DG0, cell data)
and c; with a free surface k_r; with mechanics the displacement (P1), p' and q
(DG0). The CSV has a row per accepted step with the fines and water balances.
Files are written collectively (XDMF) or by rank 0 only (CSV).
"""
from __future__ import annotations

import csv
from pathlib import Path

import dolfinx
import dolfinx.io
import numpy as np

from . import compat


class XdmfSeries:
    """Writes the model's fields at chosen times to ``path`` (.xdmf with its .h5)."""

    def __init__(self, model, path):
        self.model = model
        self.path = Path(path)
        if model.domain.comm.rank == 0:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        model.domain.comm.barrier()
        mesh = model.domain.mesh
        self.file = dolfinx.io.XDMFFile(mesh.comm, str(self.path), "w")
        self.file.write_mesh(mesh)
        flow = model.flow
        self.head = dolfinx.fem.Function(flow.V, name="head")
        self._head_expr = compat.expression(flow.head(), flow.V)
        self.conductivity = dolfinx.fem.Function(model.V0, name="hydraulic_conductivity")
        self._conductivity_expr = compat.expression(flow.hydraulic_conductivity(), model.V0)
        self.fields = [flow.p, self.head, model.q_cell, model.phi, model.fc, model.m_e, self.conductivity]
        if model.transport is not None:
            self.fields.append(model.transport.c)
        if flow.unconfined is not None:
            self.fields.append(flow.k_r)
        self.displacement = None
        if model.mechanics is not None:
            # XDMF holds fields of the mesh's own degree: u (P2) is written interpolated to P1
            V1 = compat.function_space(mesh, "P", 1, shape=(model.domain.gdim,))
            self.displacement = dolfinx.fem.Function(V1, name="displacement")
            self.p_eff = dolfinx.fem.Function(model.V0, name="mean_effective_stress")
            self.q_dev = dolfinx.fem.Function(model.V0, name="deviator_stress")
            self.fields += [self.displacement, self.p_eff, self.q_dev]

    def write(self, t: float) -> None:
        self.head.interpolate(self._head_expr)
        self.conductivity.interpolate(self._conductivity_expr)
        if self.displacement is not None:
            self.displacement.interpolate(self.model.mechanics.u)
            self.p_eff.x.array[:], self.q_dev.x.array[:] = self.model.mechanics.cell_invariants()
        for f in self.fields:
            self.file.write_function(f, t)

    def close(self) -> None:
        self.file.close()


class IntegralsCsv:
    """One row per accepted step: the model's integrals plus the step report."""

    def __init__(self, path, comm):
        self.path = Path(path)
        self.comm = comm
        self.rows: list[dict] = []

    def append(self, model, report) -> dict:
        row = model.integrals()
        row.update(dt_s=report.dt, coupling_iterations=report.iterations,
                   splitting_residual=report.splitting_residual, rejections=report.rejections,
                   linear_iterations=report.linear_iterations)
        if model.transport is not None:
            lo, hi = model.transport.bounds()
            row.update(c_min=lo, c_max=hi)
        self.rows.append(row)
        return row

    def write(self) -> Path:
        if self.comm.rank == 0 and self.rows:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with self.path.open("w", newline="") as handle:
                writer = csv.DictWriter(handle, fieldnames=list(self.rows[0]))
                writer.writeheader()
                for row in self.rows:
                    writer.writerow({k: (f"{v:.12g}" if isinstance(v, (float, np.floating)) else v)
                                     for k, v in row.items()})
        return self.path
