"""Re-shelving, end to end: demonstrations in simulation, TPGP in 3-D, execution on the simulated Panda.

The pipeline of `tpgp reshelve` (Sec. V of the paper), every step through the
public API:

1. **Record** demonstrations with the simulated kinesthetic demonstrator
   (`robot.demonstrator.Demonstrator`): frames from perception before each
   demo, TCP position / orientation / gripper at a fixed rate; saved as a
   `skills` demonstration set (`.npz`, the schema of `skills.demos`).
2. **Fit** TPGP in 3-D with the robot base, the carton and the goal as frames
   (``frames=("base", "carton", "goal")``, the default). Measured on the same 10
   + 3 recorded demos and 10 trial configurations: without the base frame the
   lift-and-carry, led by the carton frame, turns with the carton's yaw and
   overshoots out of the Panda's reach (4 of 10 rollouts had attractors IK could
   not reach, mean Frechet to the demonstrator 16.8 cm); with it, 0 of 10 and
   13.9 cm.
   The split: the local policies learn from the ``--demos`` *policy* demos;
   the frame relevance GP from ``relevance_demos`` further demos recorded in
   other configurations, which the policies never see (Sec. III-D).
3. For each **trial**: sample a new configuration, build the station,
   **perceive** the frames from the AprilTags, **roll out** offline from the
   TCP's position, attach orientation and gripper from the most correlated
   training point (Sec. V), **check** every attractor with IK, **track** them
   with the impedance controller, and **judge** the placement: the carton on
   the goal board within 3 cm of the goal, upright within 15 deg, released,
   the robot clear of it. A trial that raises is a failure with its reason; it
   never stops the run.
4. **Metrics** (the paper's Tables IV-VI, in cm): the average minimum distance
   of the generated TCP path to each goal, and the average discrete Frechet
   distance to the demonstrator's trajectory for the same configuration, on the
   training configurations (against the recorded demos) and on the trial
   configurations (against the demonstrator's planned path there).

Orientation (Sec. V): ``orientation="frame"`` (the default) takes the most
correlated training point's orientation *expressed in the most relevant
frame* and maps it through that frame's current rotation; the carton's yaw
varies by +-45 deg, so a hand orientation copied in global coordinates
("global", the paper's literal recipe, also offered) would close the fingers
on the carton's edges instead of its faces. The carton's square section makes
its four side-face grasps equivalent; among them the one closest to the
demonstrated hand orientation is used (each matched local orientation folded
onto one face pair, then one choice per rollout, so the hand does not flip
between steps); the frames' orientations are blended with the relevance
weights, like the positions. Measured on 20 trial
configurations with a 10 + 3 demo skill, the hand's yaw error against the
nearest pair of carton faces at the grasp is 0.1 deg median (0.3 max) with
"frame" and 20.8 deg median (44.6 max, 18 of 20 above 5 deg) with "global";
with ~5 mm between each open finger and the carton, "global" cannot grasp.

Execution details beyond the paper's recipe (all in `ReshelvingSkill.attractors`):
gripper actions are blocking (the arm holds while the fingers move); where the
hand closes and opens, the path is brought sideways onto the learned grasp and
place points (`refine_contacts`), because the open fingers clear the carton by
only ~5 mm; and the hand hovers 0.5 s above the carton before going down. The
reported metrics are those of the TPGP rollout itself, before these steps.

Every step through the public API (the README's example)::

    from robot.scenario import load_scenario, sample_configuration
    from robot.station import build_station
    from robot.demonstrator import perceive_frames
    from robot.execution import execute, evaluate_placement
    from perception import default_camera_configs
    from skills import load_demonstrations
    from tpgp.reshelving import ReshelvingSkill, check_attractors_ik

    policy = load_demonstrations("out/reshelve/demos.npz")              # frames [base, carton, goal]
    relevance = load_demonstrations("out/reshelve/relevance_demos.npz")
    skill = ReshelvingSkill.fit(policy, relevance)                      # TPGP, frames carton + goal
    scenario = load_scenario()
    cameras = default_camera_configs()
    station = build_station(scenario, sample_configuration(7, scenario), camera_configs=cameras)
    frames, _ = perceive_frames(station, cameras)                       # from the AprilTags
    p, q = station.tcp_pose()
    attractors, rollout = skill.attractors(p, q, frames)                # offline generation
    check_attractors_ik(station, attractors)                            # raises naming a bad index
    execute(station, attractors, check=False)
    print(evaluate_placement(station, position_tol=0.03, tilt_tol_deg=15, require_clear=True))

Goals of the distance metric: goal 1 is where the teacher closed the gripper,
in the carton frame; goal 2 where the teacher opened it, in the goal frame;
each averaged over the policy demos and mapped into a configuration through
its frames.
"""

from __future__ import annotations

import json
import math
import os
import time
import traceback
from dataclasses import asdict, dataclass, field

import numpy as np

from tpgp.report import jsonable as _jsonable, write_json  # noqa: F401  (re-exported)

FRAME_CHOICES = ("base", "carton", "goal")
ORIENTATIONS = ("frame", "global")
# Yaw symmetry of each frame's object (rad): the carton's square section repeats every 90 deg.
YAW_SYMMETRY = {"carton": math.pi / 2}
GRIPPER_THRESHOLD = 0.04  # m: a commanded width below closes the hand
SUCCESS_POSITION_TOL = 0.03
SUCCESS_TILT_TOL_DEG = 15.0
META_SUFFIX = ".reshelve.json"


class ReshelvingError(ValueError):
    """The re-shelving pipeline was given something it cannot use; the message says what to do."""


# ------------------------------------------------------------------------------------------ seeds
def configuration_seed(seed: int, kind: str, index: int) -> int:
    """Seed of the configuration `index` of `kind` ("demo", "relevance", "trial") for run `seed`.

    Disjoint ranges per kind, so demo, relevance and trial configurations never coincide and
    the trials of one seed are shared by every setting of a study.
    """
    offsets = {"demo": 0, "relevance": 20_000, "trial": 50_000}
    if kind not in offsets:
        raise ReshelvingError(f"kind = {kind!r}; one of {sorted(offsets)}")
    return 100_000 * int(seed) + offsets[kind] + int(index)


# ------------------------------------------------------------------------------------------ rotations
def _quat_to_matrix(q) -> np.ndarray:
    """(..., 4) w x y z -> (..., 3, 3)."""
    from scipy.spatial.transform import Rotation

    q = np.asarray(q, float)
    return Rotation.from_quat(q[..., [1, 2, 3, 0]].reshape(-1, 4)).as_matrix().reshape(q.shape[:-1] + (3, 3))


def _matrix_to_quat(R) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    R = np.asarray(R, float)
    q = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat()[:, [3, 0, 1, 2]]
    return q.reshape(R.shape[:-2] + (4,))


def _rz(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _angle_between(R1, R2) -> np.ndarray:
    """Rotation angle of R1^T R2, batched (..., 3, 3)."""
    tr = np.einsum("...ji,...ji->...", R1, R2)
    return np.arccos(np.clip((tr - 1.0) / 2.0, -1.0, 1.0))


def continuous_quaternions(q) -> np.ndarray:
    """Unit quaternions (T, 4) with signs flipped so neighbours lie in one hemisphere."""
    q = np.array(q, float)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    for k in range(1, len(q)):
        if np.dot(q[k], q[k - 1]) < 0:
            q[k] = -q[k]
    return q


def smooth_quaternions(q, window: int = 5) -> np.ndarray:
    """Moving average of sign-aligned quaternions (T, 4), renormalised: removes step-to-step jitter."""
    q = continuous_quaternions(q)
    if window <= 1 or len(q) < 3:
        return q
    k = np.ones(window) / window
    pad = window // 2
    padded = np.concatenate([np.repeat(q[:1], pad, 0), q, np.repeat(q[-1:], pad, 0)])
    out = np.stack([np.convolve(padded[:, i], k, mode="valid") for i in range(4)], axis=1)[:len(q)]
    return out / np.linalg.norm(out, axis=1, keepdims=True)


# ------------------------------------------------------------------------------------------ data
def training_demonstrations(demos, frame_names, names=FRAME_CHOICES):
    """Demos restricted to the frames `frame_names`, with the orientation in each frame added.

    Each recorded demo has frames ``names`` (base, carton, goal) and extras
    orientation (T, 4), gripper (T, 1), gripper_command (T, 1). The result keeps
    the chosen frames in order and adds ``orientation_in_<frame>``: the TCP
    orientation ``R_m^T R_WT`` as a quaternion, for `orientation="frame"`.
    """
    from skills import Demonstration

    frame_names = tuple(frame_names)
    unknown = [n for n in frame_names if n not in names]
    if unknown or not frame_names or len(set(frame_names)) != len(frame_names):
        raise ReshelvingError(f"frames {list(frame_names)}: choose distinct names among {list(names)}")
    idx = [list(names).index(n) for n in frame_names]
    out = []
    for i, demo in enumerate(demos):
        if demo.n_frames != len(names):
            raise ReshelvingError(f"demo {i} has {demo.n_frames} frames; a re-shelving demo set records {list(names)}")
        for key in ("orientation", "gripper_command"):
            if key not in demo.extras:
                raise ReshelvingError(f"demo {i} lacks the extra '{key}'; record demos with robot.demonstrator")
        R_WT = _quat_to_matrix(demo.extras["orientation"])
        extras = {k: v for k, v in demo.extras.items() if not k.startswith("orientation_in_")}
        frames = [demo.frames[j] for j in idx]
        for name, f in zip(frame_names, frames):
            extras[f"orientation_in_{name}"] = continuous_quaternions(_matrix_to_quat(f.rotation.T @ R_WT))
        out.append(Demonstration(demo.positions, frames, extras, dt=demo.dt))
    return out


def demo_goals_local(demos, frame_names) -> dict:
    """Goals of the distance metric, local to their frames: where the gripper closes
    (carton frame) and where it opens again (goal frame), averaged over `demos`.

    `demos` carry the frames [base, carton, goal]. Returns {"carton": (3,), "goal": (3,)}.
    """
    grasp, place = [], []
    for demo in demos:
        closed = demo.extras["gripper_command"][:, 0] < GRIPPER_THRESHOLD
        if not closed.any():
            raise ReshelvingError("a demo never closes the gripper; it cannot define the grasp goal")
        k_close = int(np.argmax(closed))
        after = np.flatnonzero(~closed[k_close:])
        k_open = k_close + int(after[0]) if after.size else len(closed) - 1
        grasp.append(demo.frames[1].to_local(demo.positions[k_close]))
        place.append(demo.frames[2].to_local(demo.positions[k_open]))
    return {"carton": np.mean(grasp, axis=0), "goal": np.mean(place, axis=0)}


def goals_global(goals_local: dict, frames3) -> np.ndarray:
    """(2, 3) grasp and place goals for frames [base, carton, goal]."""
    return np.stack([frames3[1].to_global(goals_local["carton"]), frames3[2].to_global(goals_local["goal"])])


# ------------------------------------------------------------------------------------------ the skill
#: TPGP options the re-shelving skill uses unless told otherwise (on top of TPGP's own
#: defaults). In the carton's frame the descent, the hover and the lift of every demo lie on one
#: vertical line, so eq. (3)'s closest point is a near-tie along it and the plain argmin put the
#: 4-demo grasp keypoints anywhere from the hover to the lift (grasp phases after alignment
#: 0.25-0.40; with the tie-break 0.29-0.33); the "velocity" augmentation label (TPGP's default
#: too, named here so the skill does not change with it) keeps the sharp descent-lift turn.
#: Measured on the 4 training demos of the study: rollout-to-grasp distance 4.4 cm max -> 0.1 cm,
#: place 1.2 -> 0.3 cm (then 4-demo study success 40 % -> 100 %). The correction horizon and
#: the paper's plain risk term (no variance floor) are named for the same reason: the re-shelving
#: study was measured with them, before TPGP's 2-D defaults changed to 5 and 0.3 (and later to
#: 2); the far horizon (25, TPGP's default) is named too.
RESHELVING_TPGP_OPTIONS = {"keypoint_tolerance": 0.02, "augment_label": "velocity",
                           "augment_horizon": 10, "augment_horizon_far": 25,
                           "risk_variance_floor": 0.0, "end_rest": 0,   # the study had no rest samples
                           "augment_horizon_to_go": 0.0,                # nor the cap before the origins
                           "relevance_outlier_weight": 0.0}             # nor the outlier density (0.3 since session 19)


@dataclass
class SkillSettings:
    frames: tuple = ("base", "carton", "goal")
    orientation: str = "frame"
    variance_minimisation: bool = True
    rate_hz: float = 20.0
    seed: int = 0
    method: str = "tpgp"
    contact_refinement: float = 2.0
    tpgp_options: dict = field(default_factory=dict)


class ReshelvingSkill:
    """A trained re-shelving skill: TPGP (or the TPGMM baseline) plus what execution needs.

    Build with `ReshelvingSkill.fit(policy_demos, relevance_demos, ...)` from recorded demos
    (frames [base, carton, goal]), or `ReshelvingSkill.load(path)`.
    """

    def __init__(self, model, settings: SkillSettings, goals_local: dict, info: dict | None = None):
        self.model = model
        self.settings = settings
        self.goals_local = {k: np.asarray(v, float) for k, v in goals_local.items()}
        self.info = dict(info or {})

    @property
    def frame_names(self) -> tuple:
        return tuple(self.settings.frames)

    @classmethod
    def fit(cls, policy_demos, relevance_demos, *, frames=("base", "carton", "goal"), orientation: str = "frame",
            variance_minimisation: bool = True, seed: int = 0, rate_hz: float = 20.0, method: str = "tpgp",
            progress: bool = False, **tpgp_options) -> "ReshelvingSkill":
        """Fit TPGP's local policies on `policy_demos` and its relevance GP on `relevance_demos`
        (recorded demos with frames [base, carton, goal]). ``method="tpgmm"`` fits the baseline
        on the policy demos (it has no relevance set; orientation then falls back to "global").
        `tpgp_options` go to `TPGP` on top of `RESHELVING_TPGP_OPTIONS`
        (e.g. ``keypoint_tolerance=0.0`` gives TPGP's own alignment)."""
        if orientation not in ORIENTATIONS:
            raise ReshelvingError(f"orientation = {orientation!r}; choose one of {ORIENTATIONS}")
        settings = SkillSettings(frames=tuple(frames), orientation=orientation,
                                 variance_minimisation=bool(variance_minimisation), rate_hz=float(rate_hz),
                                 seed=int(seed), method=method, tpgp_options=dict(tpgp_options))
        pol = training_demonstrations(policy_demos, frames)
        t0 = time.perf_counter()
        if method == "tpgp":
            from skills import TPGP

            tpgp_options = {**RESHELVING_TPGP_OPTIONS, **tpgp_options}
            settings.tpgp_options = dict(tpgp_options)
            rel = training_demonstrations(relevance_demos, frames)
            model = TPGP(seed=seed, variance_minimisation=variance_minimisation, progress=progress,
                         **tpgp_options).fit(pol, rel)
        elif method == "tpgmm":
            from skills import TPGMM

            model = TPGMM(seed=seed, **tpgp_options).fit(pol)
        else:
            raise ReshelvingError(f"method = {method!r}; choose 'tpgp' or 'tpgmm'")
        info = {"fit_s": time.perf_counter() - t0, "n_policy_demos": len(policy_demos),
                "n_relevance_demos": len(relevance_demos) if method == "tpgp" else 0}
        return cls(model, settings, demo_goals_local(policy_demos, frames), info)

    # ------------------------------------------------------------------ persistence
    def save(self, path) -> list[str]:
        """Write the skill: the TPGP file at `path` and its settings in `path + ".reshelve.json"`."""
        if self.settings.method != "tpgp":
            raise ReshelvingError("only a TPGP skill can be saved (the TPGMM baseline is refitted each time)")
        path = str(path)
        self.model.save(path)
        meta = {"format": "tpgp.reshelving", "version": 1, "settings": asdict(self.settings),
                "goals_local": {k: v.tolist() for k, v in self.goals_local.items()}, "info": self.info}
        with open(path + META_SUFFIX, "w") as f:
            json.dump(meta, f, indent=2)
        return [path, path + META_SUFFIX]

    @classmethod
    def load(cls, path) -> "ReshelvingSkill":
        from skills import TPGP, SkillFileError

        path = str(path)
        if not os.path.exists(path + META_SUFFIX):
            raise SkillFileError(f"{path + META_SUFFIX} does not exist; a re-shelving skill is saved as {path} plus "
                                 f"that settings file (write both with `tpgp reshelve --out DIR`)")
        with open(path + META_SUFFIX) as f:
            try:
                meta = json.load(f)
            except json.JSONDecodeError as e:
                raise SkillFileError(f"{path + META_SUFFIX} is not valid JSON ({e})") from None
        if meta.get("format") != "tpgp.reshelving":
            raise SkillFileError(f"{path + META_SUFFIX} is not a re-shelving skill settings file")
        s = meta["settings"]
        s["frames"] = tuple(s["frames"])
        return cls(TPGP.load(path), SkillSettings(**s), meta["goals_local"], meta.get("info", {}))

    # ------------------------------------------------------------------ generation
    def select_frames(self, frames3) -> list:
        return [frames3[FRAME_CHOICES.index(n)] for n in self.frame_names]

    def rollout(self, start_position, frames3):
        """Roll the position skill out from `start_position` under frames [base, carton, goal]
        (variance minimisation as `settings.variance_minimisation`)."""
        return self.rollout_many(np.asarray(start_position, float)[None], [frames3])[0]

    def rollout_many(self, starts, frame_lists3):
        """Batched rollouts: starts (B, 3), B lists of frames [base, carton, goal]."""
        frames = [self.select_frames(f) for f in frame_lists3]
        if self.settings.method == "tpgmm":
            return [self.model.rollout(np.asarray(s, float), f) for s, f in zip(starts, frames)]
        return self.model.rollout(np.asarray(starts, float), frames,
                                  variance_minimisation=self.settings.variance_minimisation)

    def with_settings(self, **changes) -> "ReshelvingSkill":
        """The same trained model with other generation settings (e.g. variance_minimisation=False:
        the risk term acts only at rollout time, so the paper's ablation needs no refit)."""
        import dataclasses

        return ReshelvingSkill(self.model, dataclasses.replace(self.settings, **changes), self.goals_local, self.info)

    def orientations(self, out, frames3, mode: str | None = None) -> np.ndarray:
        """(T, 4) orientation commands for rollout `out` (extras of the most correlated point, Sec. V).

        "global": the matched point's recorded orientation as is (the paper's recipe).
        "frame": the matched point's orientation in each frame m, ``R_m^T R_WT``, mapped by
        frame m's rotation now, and blended with the relevance weights alpha_m(phi), as the
        positions are: the hand turns with the carton while the carton frame leads and with
        the goal while the goal frame leads, smoothly in between. For an object with a yaw
        symmetry (the carton's four side faces) the equivalent grasp closest to the matched
        global orientation over the steps that frame leads is used, one choice per rollout.
        """
        mode = mode or self.settings.orientation
        if mode not in ORIENTATIONS:
            raise ReshelvingError(f"orientation = {mode!r}; choose one of {ORIENTATIONS}")
        q_global = out.extras["orientation"]
        if mode == "global" or not any(k.startswith("orientation_in_") for k in out.extras):
            return smooth_quaternions(q_global)
        frames = self.select_frames(frames3)
        R_glob = _quat_to_matrix(q_global)
        alpha = np.asarray(out.relevance, float)
        best = np.argmax(alpha, axis=1)
        per_frame = []
        for m, name in enumerate(self.frame_names):
            R_loc = _quat_to_matrix(out.extras[f"orientation_in_{name}"])
            R_m = frames[m].rotation
            sym = YAW_SYMMETRY.get(name)
            if sym:
                # matched points of different demos hold the object by different, equivalent faces:
                # fold each local orientation onto one representative (local yaw in [-sym/2, sym/2)) ...
                psi = np.arctan2(R_loc[:, 1, 0], R_loc[:, 0, 0])
                turns = np.round(psi / sym)
                R_loc = np.einsum("tij,tjk->tik", np.stack([_rz(-t * sym) for t in turns]), R_loc)
                # ... then pick one equivalent grasp for the whole rollout
                lead = best == m if np.any(best == m) else np.ones(len(best), bool)
                cands = [np.einsum("ij,jk,tkl->til", R_m, _rz(k * sym), R_loc) for k in range(int(round(2 * math.pi / sym)))]
                costs = [float(_angle_between(c[lead], R_glob[lead]).sum()) for c in cands]
                R_cmd = cands[int(np.argmin(costs))]
            else:
                R_cmd = np.einsum("ij,tjk->tik", R_m, R_loc)
            per_frame.append(continuous_quaternions(_matrix_to_quat(R_cmd)))
        Q = np.stack(per_frame, axis=1)                                   # (T, M, 4)
        ref = Q[np.arange(len(best)), best]                               # the leading frame's, per step
        Q = np.where((np.einsum("tmi,ti->tm", Q, ref) < 0)[..., None], -Q, Q)
        q = np.einsum("tm,tmi->ti", alpha, Q)
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        return smooth_quaternions(q)

    def gripper_commands(self, out, median: int = 5) -> np.ndarray:
        """(T,) open/closed widths from the matched points' gripper commands, median-filtered."""
        from scipy.ndimage import median_filter

        from robot.attractors import GRIPPER_CLOSED, GRIPPER_OPEN

        closed = (out.extras["gripper_command"][:, 0] < GRIPPER_THRESHOLD).astype(float)
        if median > 1:
            closed = median_filter(closed, size=median, mode="nearest")
        return np.where(closed > 0.5, GRIPPER_CLOSED, GRIPPER_OPEN)

    def gripper_actions(self, positions, gripper, frames3, window: int = 30):
        """Where the hand closes and opens: (close index, open index) into the rollout, or None.

        The matched points' commands switch where the demos' progress did, which can lag
        the generated path by a few steps (the rollout passes through the teacher's pause
        at the carton without stopping). The switch is moved, within `window` steps, to
        the step closest to where the teacher operated the gripper: the learned grasp goal
        in the carton frame for closing, the place goal in the goal frame for opening.
        """
        g = np.asarray(gripper)
        closed = g < GRIPPER_THRESHOLD
        if not closed.any():
            return None
        # one grasp: gaps shorter than `gap` steps (stray matches) are bridged, the longest closed run kept
        gap = max(1, int(round(1.0 * self.settings.rate_hz)))
        runs = _runs(closed)
        merged = []
        for a, b in runs:
            if merged and a - merged[-1][1] <= gap:
                merged[-1] = (merged[-1][0], b)
            else:
                merged.append((a, b))
        kc, end = max(merged, key=lambda r: r[1] - r[0])
        ko = end if end < len(g) else None
        goals = goals_global(self.goals_local, frames3)

        def nearest(k, goal, lo, hi):
            lo, hi = max(lo, k - window), min(hi, k + window)
            d = np.linalg.norm(positions[lo:hi + 1] - goal, axis=1)
            return lo + int(np.argmin(d))

        kc = nearest(kc, goals[0], 1, (ko - 1) if ko is not None else len(g) - 1)
        if ko is not None:
            ko = nearest(ko, goals[1], kc + 1, len(g) - 1)
        return kc, ko

    def refine_contacts(self, positions, actions, frames3, window_s: float, max_offset: float = 0.03,
                        descent_start: int | None = None) -> np.ndarray:
        """Bring the path to the learned contact points where the gripper acts.

        The carton leaves 6 mm between each open finger and its faces; a rollout a few
        millimetres off sideways lands a finger on the carton's top. Over `window_s` seconds
        before the hand closes (opens) the attractors are shifted, with a smooth ramp, by
        the offset between the rollout at that step and the learned grasp (place) goal,
        i.e. where the teacher closed (opened) the hand, in the carton (goal) frame as now
        perceived: sideways onto the point, heights shifted by the offset at the action, in
        full from `window_s` / 2 before the action; the shift fades out likewise afterwards.
        A rollout farther than `max_offset` from the point at the action is left as it is.
        `descent_start` (a step before the grasp, the hover point) makes the shift full from
        there to the grasp, ramping in before it: the fingers pass the carton's top edge
        during the final descent, so that whole descent must be on the grasp point, not only
        its last `window_s` / 2 (a finger 6 mm off lands on the top). The metrics are
        computed on the TPGP rollout itself, before this refinement.
        """
        P = np.array(positions, float)
        n = max(1, int(round(window_s * self.settings.rate_hz)))
        goals = goals_global(self.goals_local, frames3)
        kc, ko = actions
        ramp = lambda x: x * x * (3 - 2 * x)  # noqa: E731  smoothstep
        for k, goal in ((kc, goals[0]), (ko, goals[1])):
            if k is None or np.linalg.norm(goal - P[k]) > max_offset:
                continue  # the rollout is not near this contact point: leave it as generated
            dz = goal[2] - P[k, 2]
            w = np.zeros(len(P))
            lo, hi = max(0, k - n), min(len(P), k + n + 1)
            idx = np.arange(lo, hi)
            w[lo:hi] = ramp(np.clip(2.0 * (1.0 - np.abs(idx - k) / n), 0.0, 1.0))   # in full within n/2
            if k == kc and descent_start is not None and descent_start < k:
                # in full over the whole final descent, ramping in over n/2 steps before it
                before = np.arange(max(0, descent_start - n // 2), descent_start)
                w[before] = np.maximum(w[before], ramp(1.0 - (descent_start - before) / max(1, n // 2)))
                w[descent_start:k + 1] = 1.0
            # sideways onto the contact point, heights shifted so the path ends at it
            P[:, :2] = (1.0 - w[:, None]) * P[:, :2] + w[:, None] * goal[None, :2]
            P[:, 2] += w * dz
        return P

    def attractors(self, start_position, start_quaternion, frames3, orientation: str | None = None,
                   grasp_dwell: float = 0.8, release_dwell: float = 0.6, contact_refinement: float | None = None,
                   hover_dwell: float = 0.5, hover_clearance: float = 0.045):
        """Offline generation (Sec. V): (AttractorSequence, RolloutResult) for the perceived frames.

        The first attractor is the TCP's current pose; orientation and gripper come from the
        most correlated training point at each step (`orientations`, `gripper_commands`).
        Gripper actions are blocking, as a Franka Hand's grasp/move actions: where the hand
        closes (opens), the attractor is held for `grasp_dwell` (`release_dwell`) seconds
        while the fingers move (`gripper_actions` says where), and before the fingers go down
        around the carton (the last step `hover_clearance` above the grasp point) the hand
        hovers `hover_dwell` seconds so it settles sideways. `contact_refinement` (s, default
        `settings.contact_refinement`; 0 turns it off) brings the path to the learned grasp
        and place points around those actions (`refine_contacts`).
        """
        if contact_refinement is None:
            contact_refinement = self.settings.contact_refinement
        from robot.attractors import GRIPPER_CLOSED, GRIPPER_OPEN, AttractorSequence

        out = self.rollout(start_position, frames3)
        if not out.extras:
            raise ReshelvingError(f"the {self.settings.method} rollout carries no orientation/gripper extras; "
                                  "execute a TPGP skill")
        if not out.reached_end:
            raise ReshelvingError(f"the rollout did not reach phi = 1 within {len(out)} steps (phi = "
                                  f"{out.phase[-1]:.2f}); the configuration is outside what the demos cover")
        q = self.orientations(out, frames3, orientation)
        q[0] = np.asarray(start_quaternion, float) / np.linalg.norm(start_quaternion)
        q = continuous_quaternions(q)
        P = np.asarray(out.positions, float)
        g = self.gripper_commands(out)
        actions = self.gripper_actions(P, g, frames3)
        hover = None
        if actions is not None:
            # the last step `hover_clearance` above the grasp point: where the final descent starts
            goal_z = goals_global(self.goals_local, frames3)[0][2]
            above = np.flatnonzero(P[:actions[0], 2] >= goal_z + hover_clearance)
            hover = int(above[-1]) if above.size else None
        if actions is not None and contact_refinement > 0:
            P = self.refine_contacts(P, actions, frames3, contact_refinement, descent_start=hover)
        if actions is not None:
            kc, ko = actions
            g = np.full(len(P), GRIPPER_OPEN)
            g[kc:ko if ko is not None else len(P)] = GRIPPER_CLOSED
            rate = self.settings.rate_hz
            idx = np.arange(len(P))
            inserts = [(kc, int(round(grasp_dwell * rate)))]
            if ko is not None:
                inserts.append((ko, int(round(release_dwell * rate))))
            if hover_dwell > 0 and hover is not None:
                # settle above the carton before the fingers go down around it (the teacher's hover)
                inserts.append((hover, int(round(hover_dwell * rate))))
            for k, n in sorted(inserts, reverse=True):
                idx = np.concatenate([idx[:k], np.full(n, k), idx[k:]])
            P, q, g = P[idx], q[idx], g[idx]
        seq = AttractorSequence(P, q, g, self.settings.rate_hz)
        return seq, out


def _runs(mask) -> list:
    """(start, end) index pairs, end exclusive, of the True runs of a boolean array."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    d = np.diff(m.astype(int))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist()))


# ------------------------------------------------------------------------------------------ recording
def record_demonstrations(demonstrator, n: int, seed: int, kind: str, *, progress: bool = True, desc: str = ""):
    """`n` recorded demos in the configurations `configuration_seed(seed, kind, i)`."""
    from tqdm import tqdm

    from robot.scenario import sample_configuration

    out = []
    for i in tqdm(range(n), desc=desc or f"recording {kind} demos", disable=not progress, unit="demo"):
        config = sample_configuration(configuration_seed(seed, kind, i), demonstrator.scenario)
        out.append(demonstrator.record(config, seed=configuration_seed(seed, kind, i)))
    return out


def record_policy_and_relevance(demonstrator, n_policy: int, n_relevance: int, seed: int, *, jobs: int = 1,
                                workdir: str | None = None, progress: bool = True):
    """(policy demos, relevance demos) recorded serially, or by `jobs` worker processes in `workdir`."""
    if jobs > 1:
        return (record_parallel(n_policy, seed, "demo", workdir, jobs, progress, "recording policy demos"),
                record_parallel(n_relevance, seed, "relevance", workdir, jobs, progress, "recording relevance demos"))
    return (record_demonstrations(demonstrator, n_policy, seed, "demo", progress=progress,
                                  desc="recording policy demos"),
            record_demonstrations(demonstrator, n_relevance, seed, "relevance", progress=progress,
                                  desc="recording relevance demos"))


# ------------------------------------------------------------------------------------------ trials
@dataclass
class TrialResult:
    """One execution of the skill in a new configuration (JSON-ready through `to_dict`)."""

    index: int
    seed: int
    configuration: dict
    success: bool = False
    position_error: float | None = None
    tilt_deg: float | None = None
    failure_reason: str | None = None
    placement: dict | None = None
    frames_source: str = "perception"
    perceived_frames: list | None = None
    perception_error_mm: list | None = None
    ik_checked: bool = False
    n_attractors: int = 0
    goal_distance: list | None = None
    frechet: float | None = None
    sim_time: float = 0.0
    wall_time: float = 0.0
    recording: str | None = None

    def to_dict(self) -> dict:
        return asdict(self)


def _failure_reason(p) -> str | None:
    if p.success:
        return None
    parts = []
    if not p.released:
        parts.append("not released")
    if not p.on_board:
        parts.append(f"not resting on the goal board (height error {100 * p.height_error:.1f} cm, "
                     f"speed {p.speed:.3f} m/s)")
    if not p.upright:
        parts.append(f"tilted {p.tilt_deg:.0f} deg (limit {p.tilt_tol_deg:.0f})")
    if p.position_error > p.position_tol:
        parts.append(f"{100 * p.position_error:.1f} cm from the goal (limit {100 * p.position_tol:.0f})")
    if not p.robot_clear:
        parts.append(f"robot not clear of the carton ({1000 * p.clearance:.0f} mm)")
    return "; ".join(parts) or "placement failed"


def frames_to_json(frames) -> list:
    return [{"origin": f.origin.tolist(), "yaw_deg": float(np.degrees(math.atan2(f.rotation[1, 0], f.rotation[0, 0])))}
            for f in frames]


def perceive_configuration(scenario, configuration, camera_configs=None, views=None, detector=None):
    """Perceived [base, carton, goal], ground-truth frames and the home TCP pose for a configuration."""
    from perception.cameras import default_camera_configs
    from robot.demonstrator import perceive_frames
    from robot.station import build_station

    camera_configs = camera_configs if camera_configs is not None else default_camera_configs()
    station = build_station(scenario, configuration, camera_configs=camera_configs)
    frames, _ = perceive_frames(station, camera_configs, views, detector)
    p, q = station.tcp_pose()
    return frames, station.task_frames(), p, q


def run_trial(skill: ReshelvingSkill, scenario, index: int, seed: int, *, demonstrator=None, perceived=None,
              meshcat=None, record_path=None, execute_kwargs=None) -> TrialResult:
    """Sample configuration `seed`, perceive, generate, IK-check, execute, judge. Never raises.

    perceived: optional (frames3, true_frames3) from an earlier `perceive_configuration` of the
    same configuration (a study shares them between settings); otherwise perceived here.
    meshcat: show the trial in this Meshcat (attractors drawn); with `record_path`, the
    episode is also written there as a standalone HTML (`robot.visualization`).
    """
    from robot.scenario import sample_configuration

    t_wall = time.perf_counter()
    config = sample_configuration(int(seed), scenario)
    result = TrialResult(index=int(index), seed=int(seed), configuration=config.to_dict())
    station = None
    try:
        from robot.execution import evaluate_placement, execute
        from robot.station import build_station

        cams = demonstrator.camera_configs if demonstrator is not None else None
        if perceived is None:
            station = build_station(scenario, config, camera_configs=cams or _default_cams(), meshcat=meshcat)
            from robot.demonstrator import perceive_frames

            frames3, _ = perceive_frames(station, cams or _default_cams(),
                                         getattr(demonstrator, "views", None), getattr(demonstrator, "detector", None))
            true3 = station.task_frames()
        else:
            frames3, true3 = perceived
            station = build_station(scenario, config, meshcat=meshcat)
        result.perceived_frames = frames_to_json(frames3)
        result.perception_error_mm = [float(1e3 * np.linalg.norm(a.origin - b.origin))
                                      for a, b in zip(frames3[1:], true3[1:])]
        p0, q0 = station.tcp_pose()
        seq, out = skill.attractors(p0, q0, frames3)
        result.n_attractors = len(seq)
        goals = goals_global(skill.goals_local, frames3)
        from skills.metrics import frechet_distance, goal_distances

        result.goal_distance = [float(100 * v) for v in goal_distances(out.positions, goals)]
        if demonstrator is not None:
            expert = demonstrator.expert_positions(config, p0, q0, frames=true3)
            result.frechet = float(100 * frechet_distance(out.positions, expert))
        result.ik_checked = check_attractors_ik(station, seq)
        kw = dict(timeout=seq.duration + 3.0, check=False, log_rate=20.0)
        kw.update(execute_kwargs or {})
        if meshcat is not None:
            from robot.visualization import EpisodeRecording, draw_attractors, draw_goal

            draw_attractors(meshcat, seq)
            draw_goal(meshcat, station)
            with EpisodeRecording(station) as rec:
                log = execute(station, seq, **kw)
            if record_path is not None:
                result.recording = str(rec.save(record_path))
            else:
                rec.publish()
        else:
            log = execute(station, seq, **kw)
        result.sim_time = float(log.sim_time)
        placement = evaluate_placement(station, position_tol=SUCCESS_POSITION_TOL, tilt_tol_deg=SUCCESS_TILT_TOL_DEG,
                                       require_clear=True)
        result.placement = placement.to_dict()
        result.success = bool(placement.success)
        result.position_error = float(placement.position_error)
        result.tilt_deg = float(placement.tilt_deg)
        result.failure_reason = _failure_reason(placement)
    except Exception as e:  # a crashed trial is a failure with its reason; the run goes on
        result.success = False
        result.failure_reason = f"{type(e).__name__}: {e}"
        result.placement = result.placement or None
        if os.environ.get("TPGP_DEBUG"):
            traceback.print_exc()
        if station is not None and result.position_error is None:
            try:
                from robot.execution import evaluate_placement

                p = evaluate_placement(station, position_tol=SUCCESS_POSITION_TOL, tilt_tol_deg=SUCCESS_TILT_TOL_DEG)
                result.position_error, result.tilt_deg = float(p.position_error), float(p.tilt_deg)
            except Exception:  # noqa: BLE001 - the measurement is best effort after a crash
                pass
    result.wall_time = float(time.perf_counter() - t_wall)
    return result


def _default_cams():
    from perception.cameras import default_camera_configs

    return default_camera_configs()


def check_attractors_ik(station, sequence) -> bool:
    """Every attractor reachable, within joint limits, clear of table and shelf (`robot.ik`).

    Raises `robot.ik.UnreachableAttractorError` naming the first bad attractor. Returns
    False (unchecked) only while `robot.ik` is not installed in this checkout.
    """
    try:
        from robot.ik import check_attractors
    except ModuleNotFoundError as e:
        if e.name != "robot.ik":
            raise
        return False
    check_attractors(sequence, station)
    return True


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


# ------------------------------------------------------------------------------------------ the run
@dataclass
class PipelineOptions:
    """What `run_pipeline` does (the flags of `tpgp reshelve`)."""

    demos: int = 10
    relevance_demos: int = 3
    trials: int = 10
    seed: int = 0
    out: str = "out/reshelve"
    skill: str | None = None
    frames: tuple = ("base", "carton", "goal")
    orientation: str = "frame"
    variance_minimisation: bool = True
    meshcat: bool = False
    record: str | None = None
    record_trial: bool = True
    progress: bool = True
    jobs: int = 2
    tpgp_options: dict = field(default_factory=dict)


def _check_options(o: PipelineOptions) -> None:
    if o.skill is None and o.demos < 2:
        raise ReshelvingError(f"--demos {o.demos}: TPGP's local policies need at least 2 demonstrations")
    if o.skill is None and o.relevance_demos < 1:
        raise ReshelvingError(f"--relevance-demos {o.relevance_demos}: the relevance GP needs at least 1 demo "
                              "the local policies did not see")
    if o.trials < 0:
        raise ReshelvingError(f"--trials {o.trials}: pass 0 or more trials")
    if o.orientation not in ORIENTATIONS:
        raise ReshelvingError(f"--orientation {o.orientation!r}: choose one of {ORIENTATIONS}")
    training_demonstrations([], o.frames)  # validates the frame names


def run_pipeline(options: PipelineOptions, log=print) -> dict:
    """Record, train, execute, evaluate (see the module docstring). Returns the JSON report."""
    import torch

    from robot.demonstrator import FRAME_NAMES, Demonstrator
    from robot.scenario import load_scenario
    from skills import load_demonstrations, save_demonstrations

    o = options
    _check_options(o)
    torch.set_num_threads(1)
    t_start = time.perf_counter()
    os.makedirs(o.out, exist_ok=True)
    scenario = load_scenario()
    demonstrator = Demonstrator(scenario)
    files: dict = {}
    timings: dict = {}
    report: dict = {"settings": {k: v for k, v in asdict(o).items() if k != "tpgp_options"}}
    report["settings"]["frames"] = list(o.frames)

    recorded, relevance = None, None
    if o.skill is not None:
        skill = ReshelvingSkill.load(o.skill)
        files["skill"] = o.skill
        demos_file = skill.info.get("demos_file")
        if demos_file and os.path.exists(demos_file):
            recorded = [_Loaded(d) for d in load_demonstrations(demos_file)]
        log(f"loaded skill {o.skill} ({skill.settings.method}, frames {list(skill.frame_names)}, "
            f"trained on {skill.info.get('n_policy_demos')} + {skill.info.get('n_relevance_demos')} demos)")
    else:
        t0 = time.perf_counter()
        recorded, relevance = record_policy_and_relevance(demonstrator, o.demos, o.relevance_demos, o.seed,
                                                          jobs=o.jobs, workdir=os.path.join(o.out, "work"),
                                                          progress=o.progress)
        timings["record_s"] = time.perf_counter() - t0
        files["demos"] = os.path.join(o.out, "demos.npz")
        files["relevance_demos"] = os.path.join(o.out, "relevance_demos.npz")
        save_demonstrations(files["demos"], [r.demo for r in recorded], frame_names=FRAME_NAMES)
        save_demonstrations(files["relevance_demos"], [r.demo for r in relevance], frame_names=FRAME_NAMES)
        report["demonstrations"] = {"policy": [r.summary() for r in recorded],
                                    "relevance": [r.summary() for r in relevance],
                                    "attempts": int(sum(r.attempts for r in recorded + relevance))}
        log(f"recorded {len(recorded)} policy + {len(relevance)} relevance demos in {timings['record_s']:.0f} s "
            f"({report['demonstrations']['attempts']} attempts)")
        t0 = time.perf_counter()
        skill = ReshelvingSkill.fit([r.demo for r in recorded], [r.demo for r in relevance], frames=o.frames,
                                    orientation=o.orientation, variance_minimisation=o.variance_minimisation,
                                    seed=o.seed, rate_hz=demonstrator.rate_hz, progress=o.progress, **o.tpgp_options)
        timings["fit_s"] = time.perf_counter() - t0
        skill.info["demos_file"] = os.path.abspath(files["demos"])
        skill.info["relevance_demos_file"] = os.path.abspath(files["relevance_demos"])
        files["skill"] = os.path.join(o.out, "skill.pt")
        files["skill_settings"] = skill.save(files["skill"])[1]
        log(f"trained TPGP (frames {list(o.frames)}) in {timings['fit_s']:.0f} s")
    if o.orientation != skill.settings.orientation or o.variance_minimisation != skill.settings.variance_minimisation:
        skill = skill.with_settings(orientation=o.orientation, variance_minimisation=o.variance_minimisation)

    train = train_metrics(skill, recorded) if recorded else None

    meshcat = None
    if o.meshcat or ((o.record_trial or o.record) and o.trials > 0 and (o.jobs <= 1 or o.trials == 1)):
        from robot.visualization import start_meshcat

        meshcat = start_meshcat()
        if o.meshcat:
            log(f"Meshcat: {meshcat.web_url()}")
    record_path = o.record or (os.path.join(o.out, "trial_0.html") if o.record_trial else None)

    from tqdm import tqdm

    trials = []
    t0 = time.perf_counter()
    seeds = [configuration_seed(o.seed, "trial", k) for k in range(o.trials)]
    if o.jobs > 1 and not o.meshcat and o.trials > 1:
        trials = trials_parallel(files["skill"], seeds, os.path.join(o.out, "work"), o.jobs, o.progress,
                                 record_path=record_path, orientation=skill.settings.orientation,
                                 variance_minimisation=skill.settings.variance_minimisation)
    else:
        bar = tqdm(range(o.trials), desc="trials", unit="trial", disable=not o.progress)
        for k in bar:
            trials.append(run_trial(skill, scenario, k, seeds[k], demonstrator=demonstrator,
                                    meshcat=meshcat if k == 0 else None, record_path=record_path if k == 0 else None))
            bar.set_postfix(success=f"{sum(t.success for t in trials)}/{len(trials)}")
    timings["trials_s"] = time.perf_counter() - t0
    if trials and trials[0].recording:
        files["recording"] = trials[0].recording

    metrics = summarise_metrics(train, trials)
    success_rate = float(np.mean([t.success for t in trials])) if trials else None
    # plots: train rollouts + trial rollouts coloured by relevance, relevance over phi
    if skill.settings.method == "tpgp":
        files["relevance_plot"] = plot_relevance(os.path.join(o.out, "relevance.png"), skill)
        if train is not None:
            files["trajectories_plot"] = plot_trajectories(
                os.path.join(o.out, "trajectories.png"), skill, recorded, train["rollouts"],
                [r.demo.frames for r in recorded], title="training configurations: demos (grey) and TPGP rollouts")
    timings["total_s"] = time.perf_counter() - t_start
    report.update({"success_rate": success_rate, "n_trials": len(trials), "n_success": int(sum(t.success for t in trials)),
                   "trials": [t.to_dict() for t in trials], "metrics": metrics, "files": files, "timings": timings,
                   "skill": {"method": skill.settings.method, "frames": list(skill.frame_names),
                             "orientation": skill.settings.orientation,
                             "variance_minimisation": skill.settings.variance_minimisation,
                             "keypoints": np.asarray(skill.model.keypoints).tolist(), **skill.info}})
    files["json"] = os.path.join(o.out, "results.json")
    write_json(files["json"], report)
    if meshcat is not None and o.meshcat:
        report["meshcat_url"] = meshcat.web_url()
    report["_meshcat"] = meshcat
    return report


class _Loaded:
    """A demo loaded from a file, shaped like a `RecordedDemo` for the metrics."""

    def __init__(self, demo):
        self.demo = demo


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


# ------------------------------------------------------------------------------------------ parallel workers
# Recording and execution are independent per configuration, so `--jobs N` spreads them over
# N worker processes (`python -m tpgp.reshelving record|trial ...`). Workers exchange files only
# (npz demos, JSON trial records, the saved skill): no pickle crosses a process boundary.
class StoredDemo:
    """A recorded demo read back from a worker's files: the demo, its summary, its attempts."""

    def __init__(self, demo, summary: dict):
        self.demo = demo
        self._summary = summary
        self.attempts = int(summary.get("attempts", 1))

    def summary(self) -> dict:
        return self._summary


def _split(indices, jobs: int) -> list:
    groups = [list(indices[j::jobs]) for j in range(jobs)]
    return [g for g in groups if g]


def _run_workers(commands, total: int, desc: str, progress: bool) -> None:
    """Run worker command lines; each prints 'done <i>' per finished item (drives one tqdm bar)."""
    import selectors
    import subprocess
    import sys

    from tqdm import tqdm

    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    procs = [subprocess.Popen([sys.executable, "-m", "tpgp.reshelving", *c], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True, env=env) for c in commands]
    sel = selectors.DefaultSelector()
    for p in procs:
        sel.register(p.stdout, selectors.EVENT_READ, p)
    errors: dict = {}
    with tqdm(total=total, desc=desc, disable=not progress, unit="item") as bar:
        open_ = len(procs)
        while open_:
            for key, _ in sel.select():
                line = key.fileobj.readline()
                if not line:
                    sel.unregister(key.fileobj)
                    open_ -= 1
                elif line.startswith("done "):
                    bar.update(1)
    for p, c in zip(procs, commands):
        err = p.stderr.read()
        if p.wait() != 0:
            errors[" ".join(c[:3])] = err.strip().splitlines()[-5:]
    if errors:
        raise ReshelvingError(f"{len(errors)} worker(s) failed: {errors}")


def record_parallel(n: int, seed: int, kind: str, workdir: str, jobs: int, progress: bool = True, desc: str = ""):
    """`record_demonstrations` in `jobs` worker processes; returns `StoredDemo`s in index order."""
    from skills import load_demonstrations

    if n == 0:
        return []
    os.makedirs(workdir, exist_ok=True)
    cmds = [["record", "--kind", kind, "--seed", str(seed), "--indices", ",".join(map(str, g)), "--dir", workdir]
            for g in _split(list(range(n)), jobs)]
    _run_workers(cmds, n, desc or f"recording {kind} demos", progress)
    out = []
    for i in range(n):
        (demo,) = load_demonstrations(os.path.join(workdir, f"{kind}_{i}.npz"))
        with open(os.path.join(workdir, f"{kind}_{i}.json")) as f:
            out.append(StoredDemo(demo, json.load(f)))
    return out


def trials_parallel(skill_path: str, seeds, workdir: str, jobs: int, progress: bool = True, record_path=None,
                    orientation: str | None = None, variance_minimisation: bool | None = None, desc: str = "trials"):
    """`run_trial` for every seed in `jobs` worker processes; returns `TrialResult`s in order."""
    os.makedirs(workdir, exist_ok=True)
    cmds = []
    for g in _split(list(range(len(seeds))), jobs):
        c = ["trial", "--skill", skill_path, "--indices", ",".join(map(str, g)),
             "--seeds", ",".join(str(seeds[k]) for k in g), "--dir", workdir]
        if record_path is not None and 0 in g:
            c += ["--record", record_path]
        if orientation is not None:
            c += ["--orientation", orientation]
        if variance_minimisation is not None:
            c += ["--variance-minimisation", str(int(variance_minimisation))]
        cmds.append(c)
    _run_workers(cmds, len(seeds), desc, progress)
    out = []
    for k in range(len(seeds)):
        with open(os.path.join(workdir, f"trial_{k}.json")) as f:
            out.append(TrialResult(**json.load(f)))
    return out


def _worker_main(argv=None) -> int:
    import argparse

    import torch

    from robot.demonstrator import FRAME_NAMES, Demonstrator
    from robot.scenario import load_scenario, sample_configuration
    from skills import save_demonstrations

    torch.set_num_threads(1)
    p = argparse.ArgumentParser(prog="python -m tpgp.reshelving", description="re-shelving worker process")
    p.add_argument("task", choices=("record", "trial"))
    p.add_argument("--kind", default="demo")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--indices", required=True)
    p.add_argument("--seeds", default=None)
    p.add_argument("--skill", default=None)
    p.add_argument("--record", default=None)
    p.add_argument("--orientation", default=None)
    p.add_argument("--variance-minimisation", type=int, default=None)
    p.add_argument("--dir", required=True)
    a = p.parse_args(argv)
    indices = [int(i) for i in a.indices.split(",")]
    scenario = load_scenario()
    demonstrator = Demonstrator(scenario)
    if a.task == "record":
        for i in indices:
            s = configuration_seed(a.seed, a.kind, i)
            rec = demonstrator.record(sample_configuration(s, scenario), seed=s)
            save_demonstrations(os.path.join(a.dir, f"{a.kind}_{i}.npz"), [rec.demo], frame_names=FRAME_NAMES)
            write_json(os.path.join(a.dir, f"{a.kind}_{i}.json"), rec.summary())
            print(f"done {i}", flush=True)
        return 0
    skill = ReshelvingSkill.load(a.skill)
    changes = {}
    if a.orientation:
        changes["orientation"] = a.orientation
    if a.variance_minimisation is not None:
        changes["variance_minimisation"] = bool(a.variance_minimisation)
    if changes:
        skill = skill.with_settings(**changes)
    seeds = [int(s) for s in a.seeds.split(",")]
    meshcat = None
    for k, s in zip(indices, seeds):
        record = a.record if (k == 0 and a.record) else None
        if record is not None and meshcat is None:
            from robot.visualization import start_meshcat

            meshcat = start_meshcat()
        tr = run_trial(skill, scenario, k, s, demonstrator=demonstrator, meshcat=meshcat if record else None,
                       record_path=record)
        write_json(os.path.join(a.dir, f"trial_{k}.json"), tr.to_dict())
        print(f"done {k}", flush=True)
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(_worker_main())
