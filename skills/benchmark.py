"""Benchmark protocol shared by `tpgp bench2d` and `tpgp bench-pbdlib`.

Runs skills (TPGP, its ablation, the TPGMM baseline) over frame
configurations, scores the rollouts with `skills.metrics`, compares methods
with the one-sided Mann-Whitney U test (the paper's bold marks, p < 0.05),
and renders the paper's tables (Sec. IV, Tables I-III) as markdown and its
Fig. 5/6 style plots as PNG files.

Method names used in the JSON: ``tpgp``, ``tpgp-no-varmin``,
``tpgmm-viterbi``, ``tpgmm-forward``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
import numpy as np

from .errors import SkillError
from .frames import Frame
from .metrics import final_displacement_error, frechet_distance, goal_distances, mann_whitney_less

METHOD_NAMES = ("tpgp", "tpgp-no-varmin", "tpgmm-viterbi", "tpgmm-forward")
LABELS = {"tpgp": "TPGP (var. min.)", "tpgp-no-varmin": "TPGP w/o var. min.",
          "tpgmm-viterbi": "TPGMM (Viterbi)", "tpgmm-forward": "TPGMM (HSMM forward)"}
SIGNIFICANCE = 0.05


@dataclass
class Case:
    """One evaluation case: where to start, the frames, the reference
    trajectory to compare with (a demonstration or an expert trajectory), and
    the goals (frame origins, in task order)."""

    start: np.ndarray
    frames: list[Frame]
    reference: np.ndarray
    goals: np.ndarray
    target_frame: int = -1  # the frame in which the final-point error is expressed


@dataclass
class Scores:
    """Per-case metrics of one method on one set of cases."""

    goal_distance: np.ndarray  # (N, G)
    frechet: np.ndarray  # (N,)
    fde: np.ndarray  # (N,)
    rollouts: list = field(default_factory=list, repr=False)

    def summary(self) -> dict:
        return {"goal_distance": [float(v) for v in self.goal_distance.mean(axis=0)],
                "frechet": float(self.frechet.mean()), "fde": float(self.fde.mean())}


def score_rollouts(rollouts, cases: list[Case]) -> Scores:
    """Metrics of rollouts (one per case): minimum distance to each goal,
    Frechet distance to the reference, final-point error in the target frame."""
    if len(rollouts) != len(cases):
        raise SkillError(f"{len(rollouts)} rollouts for {len(cases)} cases; pass one rollout per case")
    gd, fr, fde = [], [], []
    for out, case in zip(rollouts, cases):
        pos = out.positions
        gd.append(goal_distances(pos, case.goals))
        fr.append(frechet_distance(pos, case.reference))
        fde.append(final_displacement_error(pos, case.reference, case.frames[case.target_frame]))
    return Scores(np.asarray(gd), np.asarray(fr), np.asarray(fde), list(rollouts))


def run_method(skill, cases: list[Case], desc: str = "", progress: bool = True, chunk: int = 10) -> Scores:
    """Roll a fitted skill out on every case, in batches of `chunk` (the
    batched ``rollout(starts (B, d), frame_lists)`` of TPGP and TPGMM), with a
    progress bar, and score it."""
    from tqdm import tqdm

    outs = []
    with tqdm(total=len(cases), desc=desc, disable=not progress, leave=False) as bar:
        for i in range(0, len(cases), chunk):
            part = cases[i:i + chunk]
            res = skill.rollout(np.stack([c.start for c in part]), [c.frames for c in part])
            outs += list(res)
            bar.update(len(part))
    return score_rollouts(outs, cases)


def compare(a: Scores, b: Scores) -> dict:
    """One-sided Mann-Whitney p-values that `a`'s values are lower than `b`'s,
    per field (goal distance per goal, Frechet, FDE)."""
    return {"goal_distance": [mann_whitney_less(a.goal_distance[:, g], b.goal_distance[:, g])
                              for g in range(a.goal_distance.shape[1])],
            "frechet": mann_whitney_less(a.frechet, b.frechet),
            "fde": mann_whitney_less(a.fde, b.fde)}


def results_json(scores: dict[str, dict[str, Scores]], reference: str = "tpgp", extra: dict | None = None) -> dict:
    """JSON-ready results: ``methods.<name>.{goal_distance,frechet,fde}.{split}``
    (averages; goal_distance a list per goal) with the per-case values under
    ``raw``, and ``p_values.<other>`` with the same fields: the one-sided
    Mann-Whitney p that `reference` is lower than `<other>`."""
    out: dict = {"methods": {}, "p_values": {}}
    for name, by_split in scores.items():
        entry: dict = {"goal_distance": {}, "frechet": {}, "fde": {}, "median": {}, "raw": {}}
        for split, s in by_split.items():
            summ = s.summary()
            for key in ("goal_distance", "frechet", "fde"):
                entry[key][split] = summ[key]
            entry["median"][split] = {"frechet": float(np.median(s.frechet)), "fde": float(np.median(s.fde))}
            entry["raw"][split] = {"goal_distance": s.goal_distance.tolist(), "frechet": s.frechet.tolist(),
                                   "fde": s.fde.tolist()}
        out["methods"][name] = entry
    if reference in scores:
        for name, by_split in scores.items():
            if name == reference:
                continue
            entry = {"goal_distance": {}, "frechet": {}, "fde": {}}
            for split in by_split:
                if split not in scores[reference]:
                    continue
                p = compare(scores[reference][split], by_split[split])
                for key in entry:
                    entry[key][split] = p[key]
            out["p_values"][name] = entry
    if extra:
        out.update(extra)
    return out


def _significantly_lowest(values: dict[str, np.ndarray], name: str) -> bool:
    others = [k for k in values if k != name]
    return bool(others) and all(mann_whitney_less(values[name], values[o]) < SIGNIFICANCE for o in others)


def markdown_table(scores: dict[str, dict[str, Scores]], rows: list[str], splits=("train", "test"),
                   title: str = "", fde: bool = True) -> str:
    """The paper's table layout: average distance to each goal and average
    Frechet distance (and FDE), train and test columns; a value is bold when
    the row's per-case values are significantly lower (one-sided Mann-Whitney,
    p < 0.05) than those of every other row of the table."""
    rows = [r for r in rows if r in scores]
    if not rows:
        raise SkillError("no method of this table was run")
    splits = [s for s in splits if all(s in scores[r] for r in rows)]
    G = scores[rows[0]][splits[0]].goal_distance.shape[1]
    columns = [(f"dist. goal {g + 1}", lambda s, g=g: s.goal_distance[:, g]) for g in range(G)]
    columns.append(("Frechet", lambda s: s.frechet))
    if fde:
        columns.append(("FDE", lambda s: s.fde))
    header = ["method"] + [f"{c} {sp}" for c, _ in columns for sp in splits]
    lines = []
    if title:
        lines += [f"**{title}**", ""]
    lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    cells = {r: [LABELS.get(r, r)] for r in rows}
    for _, get in columns:
        for sp in splits:
            values = {r: get(scores[r][sp]) for r in rows}
            for r in rows:
                text = f"{values[r].mean():.2f}"
                cells[r].append(f"**{text}**" if _significantly_lowest(values, r) else text)
    lines += ["| " + " | ".join(cells[r]) + " |" for r in rows]
    return "\n".join(lines)


def smoothstep(s):
    """3 s^2 - 2 s^3: 0 at 0 and 1 at 1, with zero slope at both ends."""
    s = np.asarray(s, dtype=float)
    return 3.0 * s ** 2 - 2.0 * s ** 3


def transport_blend(positions, phase, knots, frames_from, frames_to, blend=smoothstep) -> np.ndarray:
    """A trajectory carried into new frames and blended from frame to frame: a
    reference that learns nothing (`skills.references.TransportedDemos`).

    Each frame k gives a copy of `positions` (T, d), moved rigidly from
    ``frames_from[k]`` to ``frames_to[k]`` (``R' R^T (x - o) + o'``). Between the
    progress values ``knots[k]`` and ``knots[k + 1]`` the result goes from copy k
    to copy k + 1 with the weight ``blend(s)`` of the segment's normalised
    progress s; before the first knot it is copy 0, after the last the last copy.
    `phase` (T,) is the progress of each sample, `knots` (K,) increasing, one per frame.
    """
    x = np.asarray(positions, dtype=float)
    phase = np.asarray(phase, dtype=float)
    knots = np.asarray(knots, dtype=float)
    if not (len(knots) == len(frames_from) == len(frames_to) >= 1):
        raise SkillError(f"{len(knots)} knots for {len(frames_from)} and {len(frames_to)} frames; pass one knot "
                         "and one frame pair per frame")
    if x.ndim != 2 or any(f.dim != x.shape[1] for f in list(frames_from) + list(frames_to)):
        raise SkillError(f"positions have shape {x.shape}; pass (T, d) with d the frames' dimension")
    if phase.shape != x.shape[:1] or not np.all(np.isfinite(knots)) or np.any(np.diff(knots) <= 0):
        raise SkillError("transport_blend needs one progress value per sample and finite, strictly increasing knots")
    copies = np.stack([to.to_global(fr.to_local(x)) for fr, to in zip(frames_from, frames_to)])   # (K, T, d)
    k = np.clip(np.searchsorted(knots, phase, side="right") - 1, 0, len(knots) - 1)
    nxt = np.minimum(k + 1, len(knots) - 1)
    gap = np.where(nxt > k, knots[nxt] - knots[k], 1.0)
    w = np.where(nxt > k, blend(np.clip((phase - knots[k]) / gap, 0.0, 1.0)), 0.0)
    w = np.where(phase < knots[0], 0.0, w)[:, None]
    rows = np.arange(len(x))
    return (1.0 - w) * copies[k, rows] + w * copies[nxt, rows]


def frame_keypoints(frames, scale: float = 1.0) -> np.ndarray:
    """Each frame's origin and the tips of its axes at +-`scale` along them:
    (M (1 + 2 d), d) points, frame after frame."""
    scale = float(scale)
    if not (np.isfinite(scale) and scale > 0.0):
        raise SkillError(f"keypoint scale {scale}; pass a positive length (the frames' unit)")
    pts = []
    for f in frames:
        pts += [f.origin] + [f.origin + sign * scale * f.rotation[:, j] for j in range(f.dim) for sign in (1.0, -1.0)]
    return np.asarray(pts)


def transport_warp(positions, keypoints_from, keypoints_to) -> np.ndarray:
    """A trajectory carried into a new configuration by one smooth map of space:
    a reference that learns nothing (`skills.references.WarpedDemos`), in the spirit of GP
    transportation.

    The map is the thin-plate spline (`scipy.interpolate.RBFInterpolator`, an
    affine part plus the least-bending rest) that takes every keypoint (K, d) of
    `keypoints_from` exactly onto the same row of `keypoints_to`, e.g. each
    frame's `frame_keypoints` and the start. Near a frame's keypoints the
    trajectory moves (almost) rigidly with that frame, and in between it bends
    smoothly: unlike `transport_blend` it needs no progress or knots, because
    where a point moves depends on where it is, not on when it is visited.
    """
    from scipy.interpolate import RBFInterpolator
    from scipy.spatial.distance import pdist

    x = np.asarray(positions, dtype=float)
    src, dst = np.asarray(keypoints_from, dtype=float), np.asarray(keypoints_to, dtype=float)
    if src.ndim != 2 or src.shape != dst.shape or src.shape[0] < src.shape[1] + 1:
        raise SkillError(f"keypoints of shapes {src.shape} and {dst.shape}; pass two (K, d) arrays of the same "
                         "points, K > d, one row per keypoint")
    if x.ndim != 2 or x.shape[1] != src.shape[1]:
        raise SkillError(f"positions have shape {x.shape}; pass (T, d) with d the keypoints' dimension {src.shape[1]}")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(src)) and np.all(np.isfinite(dst))):
        raise SkillError("positions or keypoints contain NaN or inf; pass measured ones")
    tol = 1e-9 * max(1.0, float(np.ptp(src)), float(np.ptp(dst)))
    if min(pdist(src).min(), pdist(dst).min()) <= tol:
        # the spline's system is then singular, and a solver may return a map that misses the keypoints
        raise SkillError("two keypoints coincide, so no thin-plate spline maps them; pass distinct frames or "
                         "another scale (an axis tip may land on another frame's origin)")
    try:
        warp = RBFInterpolator(src, dst, kernel="thin_plate_spline")
    except (np.linalg.LinAlgError, ValueError) as err:
        raise SkillError(f"no thin-plate spline through these keypoints ({err}); keypoints that coincide (or all "
                         "lie on one line) cannot be mapped: pass distinct frames or another scale") from err
    return warp(x)


# ---------------------------------------------------------------- plotting
def _draw_frames(ax, frames, scale):
    for m, f in enumerate(frames):
        o, R = f.origin, f.rotation
        ax.annotate("", o + scale * R[:, 0], o, arrowprops=dict(arrowstyle="->", color="black", lw=1.5))
        ax.annotate("", o + 0.6 * scale * R[:, 1], o, arrowprops=dict(arrowstyle="->", color="0.5", lw=1.0))
        ax.text(*(o - 0.4 * scale * (R[:, 0] + R[:, 1])), str(m + 1), fontsize=8)


def plot_cases(path: str, cases: list[Case], rollouts: dict[str, list], title: str, reference_label: str,
               max_panels: int = 4, colored: str = "tpgp") -> str:
    """Fig. 5/6 style: for a few cases, the reference (demonstration or expert
    trajectory), every method's rollout and the frames; the `colored` method's
    trajectory is coloured by its most relevant frame. Writes a PNG, returns its path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    n = min(max_panels, len(cases))
    cols = 2 if n > 1 else 1
    rows_ = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows_, cols, figsize=(5 * cols, 4.5 * rows_), squeeze=False)
    styles = {"tpgp-no-varmin": dict(color="tab:purple", ls="-."), "tpgmm-viterbi": dict(color="tab:orange", ls="--"),
              "tpgmm-forward": dict(color="tab:brown", ls=":"), "tpgp": dict(color="tab:blue", ls="-")}
    frame_colors = ["tab:green", "tab:red", "tab:cyan", "tab:olive", "tab:pink"]
    for k in range(rows_ * cols):
        ax = axes[k // cols][k % cols]
        if k >= n:
            ax.axis("off")
            continue
        case = cases[k]
        span = np.ptp(np.concatenate([case.reference, case.goals]), axis=0).max()
        ax.plot(*case.reference.T, color="0.6", lw=3, alpha=0.7, label=reference_label)
        for name, outs in rollouts.items():
            pos = outs[k].positions
            if name == colored and outs[k].relevance is not None and outs[k].relevance.shape[0] == len(pos):
                seg = np.stack([pos[:-1], pos[1:]], axis=1)
                top = np.argmax(outs[k].relevance[:-1], axis=1)
                ax.add_collection(LineCollection(seg, colors=[frame_colors[i % 5] for i in top], lw=2))
                for m in range(outs[k].relevance.shape[1]):
                    ax.plot([], [], color=frame_colors[m % 5], lw=2,
                            label=f"{LABELS.get(name, name)}, frame {m + 1} most relevant")
            else:
                ax.plot(*pos.T, lw=1.5, label=LABELS.get(name, name), **styles.get(name, {}))
        ax.plot(*case.start, "ko", ms=4)
        ax.plot(*case.goals.T, "k+", ms=6)  # frame origins (and autoscale to them)
        _draw_frames(ax, case.frames, 0.08 * span)
        ax.set_aspect("equal")
        ax.autoscale_view()
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=3, fontsize=8, frameon=False)
    fig.suptitle(title)
    fig.tight_layout(rect=(0, 0.07, 1, 0.97))
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
