"""Figures like the paper's 4-11: position, error and control per axis, and the 3-D path."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def plot_flight(flight, folder: str | Path) -> list[Path]:
    """Write z.png, x.png, y.png, psi.png (position/reference, error, control) and path3d.png."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:  # optional extra
        raise SystemExit("--plot needs matplotlib: pip install 'hexagen[plot]'") from exc
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    tr = flight.trajectory
    t = tr.t
    pos = tr.s[:-1]
    name = flight.scenario.name
    written = []
    # the paper's control signals: the subsystem laws u = (K - γL) e (order z, ψ, θ, φ)
    u = tr.virtual_input
    axes = [("z", 2, 2, "v [m/s²]", u[:, 0]), ("x", 0, 0, "u₂ = θ̈ cmd [rad/s²]", u[:, 2]),
            ("y", 1, 1, "u₃ = φ̈ cmd [rad/s²]", u[:, 3]), ("psi", 8, 9, "u₄ = ψ̈ cmd [rad/s²]", u[:, 1])]
    for label, si, ri, ulabel, ctl in axes:
        fig, ax = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
        ref = tr.ref[:, ri]
        ax[0].plot(t, pos[:, si], label=label)
        ax[0].plot(t, ref, "--", label=f"{label} ref")
        ax[0].set_ylabel(f"{label} [{'rad' if label == 'psi' else 'm'}]")
        ax[0].legend(loc="best")
        ax[1].plot(t, ctl)
        ax[1].set_ylabel(ulabel)
        ax[2].plot(t, pos[:, si] - ref)
        ax[2].set_ylabel(f"error {label}")
        ax[2].set_xlabel("t [s]")
        fig.suptitle(f"{name}: {label}")
        fig.tight_layout()
        path = folder / f"{name}-{label}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    ax.plot(pos[:, 0], pos[:, 1], pos[:, 2], label="flown")
    ax.plot(tr.ref[:, 0], tr.ref[:, 1], tr.ref[:, 2], "--", label="reference")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_zlim(np.min(pos[:, 2]) - 0.5, np.max(pos[:, 2]) + 0.5)
    ax.legend()
    ax.set_title(f"{name}: trajectory tracking")
    path = folder / f"{name}-path3d.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    written.append(path)
    return written
