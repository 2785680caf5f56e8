"""Figures of recorded rollouts: a filmstrip (one row per rollout) and a side-by-side GIF.

``films`` maps a label to a list of RGB frames, e.g. ``evaluate(..., record=1)["frames"][0]``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from toyexp.plumbing import files


def filmstrip(
    films: dict[str, list[np.ndarray]], path: Path, columns: int = 6, every: int = 2
) -> None:
    """One row per objective: frames evenly spaced from the first to the last step
    (``every``: env steps between recorded frames)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not films:
        return
    fig, axes = plt.subplots(len(films), columns, figsize=(1.6 * columns, 1.7 * len(films)))
    axes = np.atleast_2d(axes)
    for row, (name, frames) in enumerate(films.items()):
        picks = np.linspace(0, len(frames) - 1, columns).round().astype(int)
        for col, k in enumerate(picks):
            ax = axes[row, col]
            ax.imshow(frames[k])
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_title(f"step {k * every}", fontsize=7)
            if col == 0:
                ax.set_ylabel(name.replace("_", "\n"), fontsize=8)
    fig.tight_layout()
    files.save_figure(fig, path, dpi=90)
    plt.close(fig)


def rollout_gif(films: dict[str, list[np.ndarray]], path: Path, size: int = 128) -> None:
    """Side-by-side GIF of the recorded episodes (each holds its last frame once finished)."""
    from PIL import Image  # a matplotlib dependency

    if not films:
        return
    length = max(len(f) for f in films.values())
    step = max(length // 100, 1)
    images = []
    for t in range(0, length, step):
        row = [frames[min(t, len(frames) - 1)] for frames in films.values()]
        strip = np.concatenate(
            [np.asarray(Image.fromarray(f).resize((size, size))) for f in row], axis=1
        )
        images.append(Image.fromarray(strip))
    with files.atomic(path, "wb") as f:
        images[0].save(
            f, format="GIF", save_all=True, append_images=images[1:], duration=100 * step, loop=0
        )
