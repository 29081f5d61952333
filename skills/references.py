"""References that learn nothing, behind the skills' interface (``fit(demos)``, ``rollout(starts,
frame_lists)``): every training demo carried into the new configuration and the copies averaged.

* `TransportedDemos`: each demo moved rigidly with the start and with each frame, blended from one
  frame's copy to the next between the common keypoints (`skills.benchmark.transport_blend`);
* `WarpedDemos`: each demo carried by one thin-plate spline of space through the start and every
  frame's origin and unit axis tips (`skills.benchmark.transport_warp`, in the spirit of GP
  transportation).

The demos are time-aligned first (`skills.alignment.align_keypoints`), so the average is taken
at equal progress.
"""

from __future__ import annotations

import numpy as np

from .alignment import align_keypoints
from .benchmark import frame_keypoints, transport_blend, transport_warp
from .demos import validate_demonstrations
from .frames import Frame, check_frame_list
from .result import RolloutResult

SAMPLES = 200


class _CarriedDemos:
    def fit(self, demos):
        demos = validate_demonstrations(demos, what="demonstrations", min_count=2)
        alignment = align_keypoints(demos)
        self.dim, self.n_frames = demos[0].dim, demos[0].n_frames
        self.u = np.linspace(0.0, 1.0, SAMPLES)
        # the start's knot, then each frame's keypoint; a keypoint at (or before) the previous one,
        # such as a frame that sits at the start, is moved just after it so the blend is defined
        knots = np.concatenate([[0.0], alignment.common])
        for i in range(1, len(knots)):
            knots[i] = max(knots[i], knots[i - 1] + 1e-6)
        self.knots = knots
        self.demos = alignment.demos
        self.paths = [np.stack([np.interp(self.u, d.phase, d.positions[:, j]) for j in range(d.dim)], 1)
                      for d in alignment.demos]
        return self

    def rollout(self, start, frames):
        start = np.asarray(start, float)
        if start.ndim == 1:
            return self.rollout(start[None], [frames])[0]
        out = []
        for s, fl in zip(start, frames):
            fl = check_frame_list(fl, self.n_frames, self.dim, "frames", model=type(self).__name__)
            copies = np.stack([self._carry(x, d, s, fl) for d, x in zip(self.demos, self.paths)])
            out.append(RolloutResult(positions=copies.mean(0), phase=self.u.copy(),
                                     relevance=np.full((SAMPLES, self.n_frames), 1.0 / self.n_frames),
                                     std=copies.std(0)))
        return out


def _with_start(start, frames):
    return [Frame(np.asarray(start, float), np.eye(len(start)))] + list(frames)


class TransportedDemos(_CarriedDemos):
    """The aligned demos moved with the start and each frame, blended between keypoints, averaged."""

    def _carry(self, x, demo, start, frames):
        return transport_blend(x, self.u, self.knots, _with_start(demo.positions[0], demo.frames),
                               _with_start(start, frames))


class WarpedDemos(_CarriedDemos):
    """The aligned demos carried by a thin-plate spline through the start and the frames' axis tips,
    averaged."""

    def _carry(self, x, demo, start, frames):
        src = np.vstack([demo.positions[0][None], frame_keypoints(demo.frames, self.scale)])
        dst = np.vstack([np.asarray(start, float)[None], frame_keypoints(frames, self.scale)])
        return transport_warp(x, src, dst)

    def fit(self, demos):
        super().fit(demos)
        # axis tips at a tenth of the demos' extent: the frames' unit whatever the data's units
        extent = np.ptp(np.concatenate([d.positions for d in self.demos]), axis=0).max()
        self.scale = 0.1 * float(extent)
        return self
