"""Figures saved through the output guard (matplotlib, Agg backend: works headless): PCK curves and
confusion matrices for the reports and the training runs."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from handkit.outputs import atomic_output_file

REPORT_TOOL = "handkit-report"


def save_figure(fig: plt.Figure, out: Path, force: bool = False) -> Path:
    """Write ``fig`` to ``out`` through the output guard (handkit.outputs) and close it."""
    try:
        with atomic_output_file(out, REPORT_TOOL, force=force) as tmp:
            fig.savefig(tmp)
    finally:
        plt.close(fig)
    return Path(out)


def plot_pck_curves(curves: dict[str, dict[str, list[float]]], out: Path, title: str, force: bool = False) -> Path:
    """One 3D PCK curve per label: ``curves[label] = {"thresholds_mm": [...], "pck_curve": [...]}``; with
    ``"pck_std"`` (the standard deviation over seeds) a band of ± one std around the curve."""
    fig, ax = plt.subplots(figsize=(5.5, 4.0), dpi=120)
    for label, c in curves.items():
        style = "--" if "mean pose" in label else "-"
        (line,) = ax.plot(c["thresholds_mm"], c["pck_curve"], style, label=label, linewidth=1.6)
        if c.get("pck_std") is not None:
            mean, std = np.asarray(c["pck_curve"], float), np.asarray(c["pck_std"], float)
            ax.fill_between(c["thresholds_mm"], mean - std, mean + std, color=line.get_color(), alpha=0.2,
                            linewidth=0)
    ax.set_xlabel("error threshold (mm)")
    ax.set_ylabel("3D PCK")
    ax.set_ylim(0, 1)
    ax.grid(alpha=0.3)
    ax.set_title(title)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    return save_figure(fig, out, force)


def plot_confusion(confusion, labels, out: Path, title: str, force: bool = False) -> Path:
    """Row-normalised confusion matrix (rows: true class, columns: predicted), counts in each cell."""
    counts = np.asarray(confusion, float)
    rates = counts / np.maximum(counts.sum(1, keepdims=True), 1)
    n = len(labels)
    side = 2.0 + 0.32 * n
    fig, ax = plt.subplots(figsize=(side + 1.0, side), dpi=120)
    im = ax.imshow(rates, cmap="Blues", vmin=0, vmax=1)
    ax.set_xticks(range(n), labels, fontsize=7)
    ax.set_yticks(range(n), labels, fontsize=7)
    ax.set_xlabel("predicted")
    ax.set_ylabel("true")
    if n <= 40:
        for i in range(n):
            for j in range(n):
                if counts[i, j]:
                    ax.text(j, i, f"{counts[i, j]:.0f}", ha="center", va="center", fontsize=6,
                            color="white" if rates[i, j] > 0.5 else "black")
    fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04, label="fraction of the true class")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return save_figure(fig, out, force)
