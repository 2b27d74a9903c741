"""Figures in the manner of the paper (matplotlib, no screen needed)."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def rev_figure(result, labels, path, title="", reference=None):
    """Four panels as Fig. 12: eroded mass, hydraulic conductivity, axial and radial strain.

    ``reference`` is an optional second result drawn dashed (e.g. another law).
    """
    fig, axes = plt.subplots(2, 2, figsize=(10, 7.5), sharex=True)
    minutes = result.t / 60.0
    panels = [
        ("(a) cumulative eroded mass [g]", lambda r: r.eroded_mass * 1e3),
        ("(b) hydraulic conductivity [cm/s]", lambda r: r.hydraulic_conductivity * 1e2),
        ("(c) axial strain [%]", lambda r: r.axial_strain * 1e2),
        ("(d) radial strain [%]", lambda r: r.radial_strain * 1e2),
    ]
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, (ylabel, get) in zip(axes.flat, panels):
        values = get(result)
        for k, label in enumerate(labels):
            ax.plot(minutes, values[:, k], color=colors[k % len(colors)], label=label)
            if reference is not None:
                ax.plot(reference.t / 60.0, get(reference)[:, k], "--", color=colors[k % len(colors)])
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    gradient_axis = axes[0, 0].twinx()
    gradient_axis.plot(minutes, result.gradient, color="0.6", lw=0.8)
    gradient_axis.set_ylabel("hydraulic gradient i [-]", color="0.5")
    for ax in axes[1]:
        ax.set_xlabel("time [min]")
    axes[0, 0].legend(loc="upper left", fontsize=8)
    failed = np.isfinite(result.failure_time)
    for k in np.flatnonzero(failed):
        for ax in axes.flat:
            ax.axvline(result.failure_time[k] / 60.0, color=colors[k % len(colors)], ls=":", lw=1)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, path)


def triaxial_figure(result, labels, path, title=""):
    """Drained triaxial: q and void ratio against axial strain (the manner of Figs. 15-16)."""
    fig, (ax_q, ax_e) = plt.subplots(1, 2, figsize=(10, 4.2))
    strain = 100 * np.asarray(result.axial_strain)
    for k, label in enumerate(labels):
        ax_q.plot(strain[:, k] if strain.ndim == 2 else strain, result.q[:, k] / 1e3, label=label)
        ax_e.plot(strain[:, k] if strain.ndim == 2 else strain, result.e[:, k], label=label)
    ax_q.set_ylabel("deviator stress q [kPa]")
    ax_e.set_ylabel("void ratio e [-]")
    for ax in (ax_q, ax_e):
        ax.set_xlabel("axial strain [%]")
        ax.grid(alpha=0.3)
    ax_q.legend(fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, path)


def save_figure(fig, path, dpi: int = 110) -> Path:
    """Write the figure to ``path`` (making its folder) and close it; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path
