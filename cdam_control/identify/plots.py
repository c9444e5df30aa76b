"""The identification's plots."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cdam_control.identify.recording import Recording
from cdam_control.identify.report import Identified


def plot(ident: Identified, recs: list[Recording], out: Path, cutoff: float) -> list[Path]:
    """Write the held-out validation plot, and the cable's frequency response where the bags carry
    the motor angle, into `out`; returns the files written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from scipy.signal import coherence, csd, welch

    out.mkdir(parents=True, exist_ok=True)
    written = []
    fig, axes = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    for t, y, yh in ident.validation[:1]:
        for j in range(2):
            axes[j].plot(t, np.degrees(y[:, j]), lw=0.8, label="measured")
            axes[j].plot(t, np.degrees(yh[:, j]), lw=0.8, ls="--", label="identified plant, recorded torques")
            axes[j].set_ylabel(f"q{j + 1} [deg]")
            axes[j].legend(loc="upper right", fontsize=8)
    axes[0].set_title(f"held-out validation: VAF {ident.vaf[0]:.1f} % / {ident.vaf[1]:.1f} %")
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(out / "validation.png", dpi=120)
    plt.close(fig)
    written.append(out / "validation.png")
    rec = recs[0]
    if rec.theta is not None:
        fs = 1.0 / rec.dt
        fig, axes = plt.subplots(2, 2, figsize=(11, 6), sharex=True)
        for j in range(2):
            defl = rec.theta[:, j] - rec.q[:, j]
            f, puu = welch(rec.u[:, j], fs=fs, nperseg=4096)
            _, pud = csd(rec.u[:, j], defl, fs=fs, nperseg=4096)
            _, coh = coherence(rec.u[:, j], defl, fs=fs, nperseg=4096)
            axes[0, j].loglog(f[1:], np.abs(pud[1:] / puu[1:]), lw=0.8)
            axes[0, j].loglog(f[1:], np.full(len(f) - 1, 1.0 / ident.params.k_s[j]), ls="--", label="1/K_s")
            axes[0, j].set_title(f"joint {j + 1}: torque -> cable deflection (closed loop)", fontsize=9)
            axes[0, j].set_ylabel("|H| [rad/(N m)]")
            axes[0, j].legend(fontsize=8)
            axes[1, j].semilogx(f[1:], coh[1:], lw=0.8)
            axes[1, j].set_ylabel("coherence")
            axes[1, j].set_xlabel("f [Hz]")
            axes[1, j].set_ylim(0, 1.05)
        fig.suptitle(
            "u -> theta - q from the run: in closed loop the controller feeds the encoder steps back, "
            "so read |H| where the coherence is high and below the cable mode",
            fontsize=8,
        )
        fig.tight_layout()
        fig.savefig(out / "cable_frequency_response.png", dpi=120)
        plt.close(fig)
        written.append(out / "cable_frequency_response.png")
    return written
