"""Plots in the manner of the paper: Fig. 3, dq_k(t) = q_k(t) - q_k(0); Fig. 4, the chamber pressures."""
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def joint_angles_figure(results, mechanism, path, reference=None):
    """dq_k(t) for every joint of the mechanism instance (paper Fig. 3)."""
    fig, ax = plt.subplots(figsize=(7, 4.2))
    k = 1
    while f"{mechanism}.q[{k}]" in results.names:
        q = results[f"{mechanism}.q[{k}]"]
        line, = ax.plot(results.time, q - q[0], label=f"$\\Delta q_{k}$")
        if reference is not None:
            qr = reference[f"{mechanism}.q[{k}]"]
            ax.plot(reference.time, qr - qr[0], ":", color="k", lw=1.0,
                    label="monolithic reference" if k == 1 else None)
        k += 1
    ax.set_xlabel("t, s")
    ax.set_ylabel("$\\Delta q_k = q_k(t) - q_k(0)$, rad")
    ax.set_title("Joint angles (cf. paper Fig. 3)")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def pressures_figure(results, cylinder, path, working=1):
    """The two chamber pressures of one cylinder, working chamber black, draining blue (paper Fig. 4)."""
    fig, ax = plt.subplots(figsize=(7, 4.2))
    draining = 2 if working == 1 else 1
    name = {1: "piston", 2: "rod"}
    ax.plot(results.time, np.asarray(results[f"{cylinder}.p{working}"]) / 1e6, color="k",
            label=f"p{working}, working ({name[working]} chamber)")
    ax.plot(results.time, np.asarray(results[f"{cylinder}.p{draining}"]) / 1e6, color="tab:blue",
            label=f"p{draining}, draining ({name[draining]} chamber)")
    ax.set_xlabel("t, s")
    ax.set_ylabel("pressure, MPa")
    ax.set_title(f"Chamber pressures of {cylinder} (cf. paper Fig. 4)")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def scenario_figures(results, scenario, out_dir, reference=None):
    """Fig. 3 for each Mechanism instance and Fig. 4 for each HydraulicCylinder instance."""
    out_dir = Path(out_dir)
    paths = []
    feeds = {c.dst: c.src for c in scenario.connections}
    for inst in scenario.instances.values():
        if inst.model == "Mechanism" and f"{inst.name}.q[1]" in results.names:
            paths.append(joint_angles_figure(results, inst.name, out_dir / f"fig3_joint_angles_{inst.name}.png",
                                             reference))
        if inst.model == "HydraulicCylinder" and f"{inst.name}.p1" in results.names:
            src = feeds.get((inst.name, "u"))
            column = f"{src[0]}.{src[1]}" if src else None
            u = results[column] if column in results.names else np.array([inst.inputs.get("u", 1.0)])
            working = 1 if np.sum(u) >= 0 else 2
            paths.append(pressures_figure(results, inst.name, out_dir / f"fig4_pressures_{inst.name}.png", working))
    return paths
