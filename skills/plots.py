"""Figures of the paper, written to PNG files (matplotlib, Agg backend).

* `plot_alignment`   Fig. 3: keypoints before and after alignment (one coordinate over phi).
* `plot_policy_field` Fig. 4: streamplot of a local policy with and without variance minimisation.
* `plot_rollouts`    Fig. 5/6: demos or generated trajectories coloured by the most relevant frame.
* `plot_relevance`   Fig. 7: relevance weights over phi.

Each function returns the path it wrote.
"""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

FRAME_COLOURS = ["tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown"]


def _save(fig, path):
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return str(path)


def _draw_frames(ax, frames, scale=0.6):
    for m, f in enumerate(frames):
        c = FRAME_COLOURS[m % len(FRAME_COLOURS)]
        ax.annotate("", xy=f.origin[:2] + scale * f.rotation[:2, 0], xytext=f.origin[:2],
                    arrowprops=dict(arrowstyle="->", color=c, lw=1.5))
        ax.plot(*f.origin[:2], "o", color=c, ms=4)


def plot_alignment(alignment, original_demos, path, coordinate: int = 0):
    """Fig. 3: `coordinate` of each demo over phi with its keypoints, before
    (left) and after (right) alignment."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    M = alignment.keypoints.shape[1]
    for i, (demo, aligned) in enumerate(zip(original_demos, alignment.demos)):
        line = axes[0].plot(demo.phase, demo.positions[:, coordinate], lw=1)[0]
        axes[1].plot(aligned.phase, aligned.positions[:, coordinate], lw=1, color=line.get_color())
        for m in range(M):
            k = alignment.keypoints[i, m]
            mk = "o^sDv"[m % 5]
            axes[0].plot(k, np.interp(k, demo.phase, demo.positions[:, coordinate]), mk,
                         color=FRAME_COLOURS[m % len(FRAME_COLOURS)], ms=6, mec="k")
            kc = alignment.warps[i](k)
            axes[1].plot(kc, np.interp(kc, aligned.phase, aligned.positions[:, coordinate]), mk,
                         color=FRAME_COLOURS[m % len(FRAME_COLOURS)], ms=6, mec="k")
    for ax, title in zip(axes, ["(a) before alignment", "(b) after alignment"]):
        ax.set_xlabel("progress phi")
        ax.set_title(title)
    axes[0].set_ylabel(f"global coordinate {'xyz'[coordinate]}")
    for m in range(M):
        axes[1].axvline(alignment.common[m], color=FRAME_COLOURS[m % len(FRAME_COLOURS)], ls=":", lw=1)
    return _save(fig, path)


def plot_policy_field(skill, frame: int, path, phase: float | None = None, grid: int = 40, margin: float = 1.5):
    """Fig. 4: streamplot of frame `frame`'s local policy (its own coordinates, 2-D)
    at progress `phase` (default: half the frame's keypoint), without (left) and
    with (right) variance minimisation, over the aligned training demos."""
    demos = skill.alignment.demos
    if phase is None:
        phase = 0.5 * float(skill.keypoints[frame])
    local = [d.local_positions(frame) for d in demos]
    allp = np.concatenate(local)
    lo, hi = allp.min(0) - margin, allp.max(0) + margin
    xs, ys = np.linspace(lo[0], hi[0], grid), np.linspace(lo[1], hi[1], grid)
    X, Y = np.meshgrid(xs, ys)
    pts = np.stack([X.ravel(), Y.ravel()], axis=1)
    fig, axes = plt.subplots(1, 2, figsize=(12, 5.5))
    for ax, vm, title in zip(axes, [False, True], ["(a) without variance minimisation", "(b) with variance minimisation"]):
        step = skill.local_step(frame, pts, phase, variance_minimisation=vm)
        U, V = step[:, 0].reshape(X.shape), step[:, 1].reshape(X.shape)
        speed = np.hypot(U, V)
        ax.streamplot(xs, ys, U, V, color=speed, cmap="viridis", density=1.3, linewidth=0.8)
        for d in local:
            ax.plot(d[:, 0], d[:, 1], "r-", lw=1)
        for d, dm in zip(local, demos):
            k = int(np.argmin(np.abs(dm.phase - phase)))
            ax.plot(*d[k], "ko", ms=3)
        ax.set_title(f"{title}, frame {frame + 1}, phi = {phase:.2f}")
        ax.set_aspect("equal")
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
    return _save(fig, path)


def _coloured_path(ax, positions, relevance, lw=2.0):
    best = np.argmax(relevance, axis=1)
    for t in range(len(positions) - 1):
        ax.plot(positions[t:t + 2, 0], positions[t:t + 2, 1], color=FRAME_COLOURS[best[t] % len(FRAME_COLOURS)], lw=lw)


def plot_rollouts(results, configurations, path, demos=None, experts=None, n: int = 6, title: str = "TPGP"):
    """Fig. 5/6: up to `n` configurations, each with its generated trajectory
    coloured by the most relevant frame, the expert (dashed) or the
    demonstration (grey) and the frames (arrows along their x-axes)."""
    n = min(n, len(results))
    cols = min(3, n)
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4.5 * cols, 4.2 * rows), squeeze=False)
    for k in range(rows * cols):
        ax = axes.flat[k]
        if k >= n:
            ax.axis("off")
            continue
        res, (start, frames) = results[k], configurations[k]
        if demos is not None:
            ax.plot(*demos[k].positions[:, :2].T, color="0.6", lw=3, alpha=0.7, label="demonstration")
        if experts is not None:
            ax.plot(*experts[k][:, :2].T, "k--", lw=1, label="expert")
        _coloured_path(ax, res.positions, res.relevance)
        ax.plot(*np.asarray(start)[:2], "ks", ms=5)
        _draw_frames(ax, frames)
        ax.set_aspect("equal")
        ax.set_title(f"{title} #{k}")
    handles = [plt.Line2D([], [], color=FRAME_COLOURS[m], lw=2, label=f"frame {m + 1} most relevant")
               for m in range(results[0].relevance.shape[1])]
    fig.legend(handles=handles, loc="lower center", ncol=len(handles))
    return _save(fig, path)


def plot_relevance(skill, path, n: int = 300):
    """Fig. 7: relevance weights alpha_m(phi) over progress, common keypoints dotted."""
    phi = np.linspace(0, 1, n)
    A = skill.relevance(phi)
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for m in range(A.shape[1]):
        c = FRAME_COLOURS[m % len(FRAME_COLOURS)]
        ax.plot(phi, A[:, m], color=c, lw=2, label=f"frame {m + 1}")
        ax.axvline(skill.keypoints[m], color=c, ls=":", lw=1)
    ax.set_xlabel("progress phi")
    ax.set_ylabel("relevance weight")
    ax.set_ylim(-0.02, 1.02)
    ax.legend()
    return _save(fig, path)
