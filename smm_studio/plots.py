"""Static plots of target vs policy marginals (matplotlib, headless)."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from smm_studio.files import atomic_write_bytes


def _feature_pairs(d: int) -> list[tuple[int, int]]:
    if d == 2:
        return [(0, 1)]
    if d == 3:
        return [(0, 1), (1, 2)]
    return [(i, i + 1) for i in range(0, d - 1, 2)] + ([(d - 2, d - 1)] if d % 2 else [])


def save_marginal_png(path: Path, target: np.ndarray, policy: np.ndarray, feature_names, title: str = "") -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pairs = _feature_pairs(target.shape[1])
    fig, axes = plt.subplots(1, len(pairs), figsize=(5 * len(pairs), 5), squeeze=False)
    for ax, (i, j) in zip(axes[0], pairs):
        ax.scatter(target[:, i], target[:, j], s=2, c="tab:blue", alpha=0.3, label="target")
        ax.scatter(policy[:, i], policy[:, j], s=2, c="tab:orange", alpha=0.5, label="policy")
        ax.set_xlabel(feature_names[i])
        ax.set_ylabel(feature_names[j])
        ax.set_aspect("equal", adjustable="datalim")
    axes[0][0].legend(loc="upper right", markerscale=5)
    fig.suptitle(title)
    fig.tight_layout()
    png = io.BytesIO()
    fig.savefig(png, format="png", dpi=90)
    plt.close(fig)
    atomic_write_bytes(path, png.getvalue())  # a temp file of its own: two evals of one run may write at once
    return path
