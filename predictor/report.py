"""The one-page picture of a forecast: PSD along the line, pressure and velocity profiles."""
from __future__ import annotations

from pathlib import Path

import numpy as np


def draw_report(path: Path, stations, flow, summary: dict, synthetic: bool) -> None:
    """Write ``report.png``: PSD along the line, pressure profile, gas and particle velocities.

    ``stations`` is the pandas table written to stations.parquet.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(8.5, 10.5), sharex=True, constrained_layout=True)
    s = stations["s_m"].to_numpy()
    cols = [c for c in stations.columns if c.startswith("mass_frac_")]
    ax = axes[0]
    if cols:
        frac = stations[cols].to_numpy()
        labels = [c.replace("mass_frac_", "") for c in cols]
        ax.stackplot(s, frac.T, labels=labels, alpha=0.85)
        ax.set_ylim(0, 1)
        ax.legend(title="size class (mm)", fontsize=7, loc="center left", bbox_to_anchor=(1.0, 0.5))
    ax.set_ylabel("mass fraction")
    br = summary["result"]["breakage_rate"]
    ax.set_title(f"{summary['layout']['name']}\nbreakage rate {100 * br['mean']:.2f} % "
                 f"(95 % CI +/- {100 * br['ci95']:.2f} %), pressure drop "
                 f"{summary['result']['pressure_drop_Pa'] / 1e3:.2f} kPa", fontsize=10)

    axes[1].plot(flow.s_m, flow.P_Pa / 1e3, color="k")
    axes[1].set_ylabel("absolute pressure (kPa)")
    axes[2].plot(flow.s_m, flow.u_g_mps, color="k", label="gas (superficial)")
    for i, d in enumerate(flow.d_class_m):
        axes[2].plot(flow.s_m, flow.u_p_mps[i], label=f"particles {d * 1e3:.2f} mm")
    axes[2].set_ylabel("velocity (m/s)")
    axes[2].set_xlabel("distance along the line s (m)")
    axes[2].legend(fontsize=7)
    ends = np.unique(flow.s_m[np.r_[True, np.diff(flow.segment_index) != 0]])
    for a in axes:
        for e in ends:
            a.axvline(e, color="0.8", lw=0.6, zorder=0)
    if synthetic:
        fig.text(0.5, 0.5, "ILLUSTRATIVE: synthetic machine functions, not fitted",
                 ha="center", va="center", rotation=30, fontsize=22, color="red", alpha=0.35)
        fig.suptitle("Illustrative forecast - machine functions are synthetic (not fitted from CFD-DEM)",
                     color="red", fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)
