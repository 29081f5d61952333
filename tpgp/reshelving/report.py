"""The paper's metrics, plots and the printed summary of a re-shelving run."""

from __future__ import annotations

import os

import numpy as np

from .base import FRAME_CHOICES
from .skill import ReshelvingSkill, goals_global

# ------------------------------------------------------------------------------------------ metrics
def train_metrics(skill: ReshelvingSkill, recorded) -> dict:
    """Rollouts on the training configurations against the recorded demos (cm)."""
    from skills.metrics import frechet_distance, goal_distances

    demos = [r.demo for r in recorded]
    outs = skill.rollout_many([d.positions[0] for d in demos], [d.frames for d in demos])
    gd, fr = [], []
    for d, out in zip(demos, outs):
        gd.append(100 * goal_distances(out.positions, goals_global(skill.goals_local, d.frames)))
        fr.append(100 * frechet_distance(out.positions, d.positions))
    return {"goal_distance": np.asarray(gd), "frechet": np.asarray(fr), "rollouts": outs}


def summarise_metrics(train: dict | None, trials) -> dict:
    """{goal_distance: {train, test}, frechet: {train, test}} averages in cm (+ per-case raw values)."""
    test_gd = np.asarray([t.goal_distance for t in trials if t.goal_distance is not None])
    test_fr = np.asarray([t.frechet for t in trials if t.frechet is not None])
    out = {"units": "cm", "goal_distance": {}, "frechet": {}, "raw": {}}
    if train is not None:
        out["goal_distance"]["train"] = train["goal_distance"].mean(0).tolist()
        out["frechet"]["train"] = float(train["frechet"].mean())
        out["raw"]["train"] = {"goal_distance": train["goal_distance"].tolist(), "frechet": train["frechet"].tolist()}
    if len(test_gd):
        out["goal_distance"]["test"] = test_gd.mean(0).tolist()
        out["raw"]["test"] = {"goal_distance": test_gd.tolist(), "frechet": test_fr.tolist()}
    if len(test_fr):
        out["frechet"]["test"] = float(test_fr.mean())
    return out


# ------------------------------------------------------------------------------------------ plots
FRAME_COLOURS = ["tab:green", "tab:red", "tab:blue"]


def plot_trajectories(path, skill: ReshelvingSkill, recorded, rollouts, frames_list, title="") -> str:
    """Demos (grey) and rollouts coloured by their most relevant frame, top view and side view."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    fig, axes = plt.subplots(1, 2, figsize=(12, 5))
    for ax, (i, j, label) in zip(axes, ((0, 1, "top view (x, y)"), (0, 2, "side view (x, z)"))):
        for r in recorded:
            ax.plot(r.demo.positions[:, i], r.demo.positions[:, j], color="0.7", lw=1)
        for out in rollouts:
            pos = out.positions
            seg = np.stack([pos[:-1][:, [i, j]], pos[1:][:, [i, j]]], axis=1)
            top = np.argmax(out.relevance[:-1], axis=1)
            ax.add_collection(LineCollection(seg, colors=[FRAME_COLOURS[m % 3] for m in top], lw=2))
        for frames3 in frames_list:
            for name, f in zip(FRAME_CHOICES[1:], frames3[1:]):
                colour = FRAME_COLOURS[skill.frame_names.index(name) % 3] if name in skill.frame_names else "0.3"
                ax.plot(f.origin[i], f.origin[j], "o", color=colour, ms=5, mec="k", mew=0.5)
        ax.set_xlabel("xyz"[i] + " [m]")
        ax.set_ylabel("xyz"[j] + " [m]")
        ax.set_title(label)
        ax.set_aspect("equal")
        ax.autoscale_view()
    for m, name in enumerate(skill.frame_names):
        axes[0].plot([], [], color=FRAME_COLOURS[m % 3], lw=2, label=f"{name} frame most relevant")
    axes[0].plot([], [], color="0.7", label="demonstrations")
    axes[0].plot([], [], "o", color="0.5", mec="k", mew=0.5, label="frame origins (colour of their frame)")
    axes[0].legend(fontsize=8)
    fig.suptitle(title or "TPGP rollouts coloured by the most relevant frame")
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return str(path)


def plot_relevance(path, skill: ReshelvingSkill) -> str:
    """Frame relevance weights over phi (the paper's Fig. 7)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    phi = np.linspace(0, 1, 201)
    alpha = skill.model.relevance(phi)
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for m, name in enumerate(skill.frame_names):
        ax.plot(phi, alpha[:, m], color=FRAME_COLOURS[m % 3], label=name)
    ax.set_xlabel("progress phi")
    ax.set_ylabel("relevance")
    ax.set_ylim(-0.02, 1.02)
    ax.legend()
    ax.set_title("frame relevance over progress")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return str(path)

def format_summary(report: dict) -> str:
    """The lines `tpgp reshelve` prints."""
    lines = []
    if report.get("success_rate") is not None:
        lines.append(f"success rate: {report['n_success']}/{report['n_trials']} = {100 * report['success_rate']:.0f} %")
    m = report["metrics"]
    for split in ("train", "test"):
        if split in m["goal_distance"]:
            gd = ", ".join(f"{v:.1f}" for v in m["goal_distance"][split])
            fr = m["frechet"].get(split)
            lines.append(f"{split}: average distance to goals (grasp, place) [cm]: {gd}; "
                         f"average Frechet distance to the demonstrator [cm]: {fr:.1f}" if fr is not None else
                         f"{split}: average distance to goals [cm]: {gd}")
    for t in report["trials"]:
        if not t["success"]:
            lines.append(f"  trial {t['index']} (seed {t['seed']}) failed: {t['failure_reason']}")
    for key, label in (("demos", "demonstrations"), ("relevance_demos", "relevance demonstrations"),
                       ("skill", "skill"), ("trajectories_plot", "trajectories plot"),
                       ("relevance_plot", "relevance plot"), ("recording", "Meshcat recording"), ("json", "results")):
        if key in report["files"]:
            lines.append(f"wrote {label}: {report['files'][key]}")
    lines.append(f"wall time: {report['timings']['total_s']:.0f} s")
    return "\n".join(lines)
