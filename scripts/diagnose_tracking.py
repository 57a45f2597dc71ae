"""Where the elbow tracking error comes from (docs/reproduction.md, figures
``tracking_sources.png`` and ``inner_loop_modes.png``):

    python scripts/diagnose_tracking.py
"""

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import nmsim  # noqa: E402

OUT = Path(__file__).resolve().parents[1] / "docs" / "figures"


def main():
    OUT.mkdir(parents=True, exist_ok=True)
    runs = {c: nmsim.simulate(criterion=c, duration=5.0) for c in (21, 27)}
    fig, axes = plt.subplots(3, 1, figsize=(7.5, 7.5), sharex=True, constrained_layout=True)
    for c, style in ((21, "--"), (27, "-")):
        ds = runs[c]
        t = ds.time.values
        e = np.degrees((ds.q_des - ds.q).sel(joint="elbow").values)
        dtau = (ds.torque_des - ds.torque).sel(joint="elbow").values
        fo = np.array([2000, 2000, 900, 900, 600, 600.0])
        ferr = np.abs(ds.force_des.values - ds.force.values) / fo
        axes[0].plot(t, e, style, color="k", label=f"criterion ({c})")
        axes[1].plot(t, dtau, style, color="C3", label=f"({c})")
        axes[2].plot(t, ferr.max(1), style, color="C0", label=f"({c})")
    axes[0].set_ylabel("elbow error (deg)")
    axes[1].set_ylabel("elbow torque deficit\n$\\Gamma_d - R F$ (N m)")
    axes[2].set_ylabel("max$_i$ |$f_{d,i} - f_i$| / $f_{o,i}$")
    axes[2].set_xlabel("time (s)")
    axes[1].axvspan(1.304, 2.036, color="C3", alpha=0.12, label="(21): m3 above its max")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper right")
    fig.suptitle("Sources of the elbow error: the force loop (kf = 10 1/s) lags both criteria")
    fig.savefig(OUT / "tracking_sources.png", dpi=150)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7.5, 3.2), constrained_layout=True)
    for mode, color in (("paper", "C1"), ("inverse-activation", "C0")):
        for c, style in ((21, "--"), (27, "-")):
            ds = nmsim.simulate(criterion=c, duration=5.0, inner_loop=mode)
            ax.plot(ds.time, np.degrees((ds.q_des - ds.q).sel(joint="elbow")), style, color=color,
                    label=f"{mode}, ({c})")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("elbow error (deg)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, ncol=2)
    ax.set_title("Inner-loop mode with activation dynamics (1) in the plant (kp = 400, kd = 80)")
    fig.savefig(OUT / "inner_loop_modes.png", dpi=150)
    plt.close(fig)


if __name__ == "__main__":
    main()
