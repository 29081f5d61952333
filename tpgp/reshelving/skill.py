"""The re-shelving skill: TPGP (or TPGMM) in 3-D over the frames [base, carton, goal], with
orientation, gripper commands and the attractors execution tracks."""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from .base import FRAME_CHOICES, GRIPPER_THRESHOLD, META_SUFFIX, ORIENTATIONS, ReshelvingError
from .rotations import (_angle_between, _matrix_to_quat, _quat_to_matrix, _rz, continuous_quaternions,
                        smooth_quaternions)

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
    # the turn (deg) after which the carton frame's object offers the same grasp
    # (`robot.scenario.ObjectSpec.yaw_symmetry`): 90 the milk carton's square section, 180 an oblong box
    yaw_symmetry_deg: float = 90.0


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

    @property
    def yaw_symmetry(self) -> dict:
        """{frame name: yaw symmetry (rad)} of the frames' objects (the carton frame's object's)."""
        return {"carton": math.radians(self.settings.yaw_symmetry_deg)}

    @classmethod
    def fit(cls, policy_demos, relevance_demos, *, frames=("base", "carton", "goal"), orientation: str = "frame",
            variance_minimisation: bool = True, seed: int = 0, rate_hz: float = 20.0, method: str = "tpgp",
            progress: bool = False, yaw_symmetry_deg: float = 90.0, **tpgp_options) -> "ReshelvingSkill":
        """Fit TPGP's local policies on `policy_demos` and its relevance GP on `relevance_demos`
        (recorded demos with frames [base, carton, goal]). ``method="tpgmm"`` fits the baseline
        on the policy demos (it has no relevance set; orientation then falls back to "global").
        `yaw_symmetry_deg`: the demos' object's (`SkillSettings`). `tpgp_options` go to `TPGP`
        (its defaults unless given, as for every skill)."""
        if orientation not in ORIENTATIONS:
            raise ReshelvingError(f"orientation = {orientation!r}; choose one of {ORIENTATIONS}")
        if not _symmetry_ok(yaw_symmetry_deg):
            raise ReshelvingError(f"yaw_symmetry_deg = {yaw_symmetry_deg!r}; pass 90 or 180")
        settings = SkillSettings(frames=tuple(frames), orientation=orientation,
                                 variance_minimisation=bool(variance_minimisation), rate_hz=float(rate_hz),
                                 seed=int(seed), method=method, tpgp_options=dict(tpgp_options),
                                 yaw_symmetry_deg=float(yaw_symmetry_deg))
        pol = training_demonstrations(policy_demos, frames)
        t0 = time.perf_counter()
        if method == "tpgp":
            from skills import TPGP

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
        """Read a skill written by `save`: the TPGP file at `path` and its settings in
        `path + ".reshelve.json"`. Anything malformed in either file is refused with a
        `SkillFileError` that says what is wrong; every setting is checked before the model is read."""
        from skills import TPGP, SkillError, SkillFileError

        path = str(path)
        meta_path = path + META_SUFFIX
        meta = _read_settings_file(path, meta_path)
        settings = _settings_from_file(meta.get("settings", _MISSING), meta_path)
        goals = _goals_from_file(meta.get("goals_local", _MISSING), meta_path)
        info = meta.get("info", {})
        if not isinstance(info, dict):
            raise SkillFileError(_bad_setting(meta_path, "'info'", info, "an object (or no entry)"))
        try:
            model = TPGP.load(path)
        except SkillFileError:
            raise
        except SkillError as e:
            raise SkillFileError(f"{path} holds a malformed skill ({e}); {_SAVE_AGAIN}") from None
        _check_model(model, settings, path)
        return cls(model, settings, goals, info)

    # ------------------------------------------------------------------ generation
    def select_frames(self, frames3) -> list:
        return [frames3[FRAME_CHOICES.index(n)] for n in self.frame_names]

    def rollout(self, start_position, frames3, start_phase: float = 0.0):
        """Roll the position skill out from `start_position` under frames [base, carton, goal]
        (variance minimisation as `settings.variance_minimisation`), from progress `start_phase`."""
        return self.rollout_many(np.asarray(start_position, float)[None], [frames3], start_phase)[0]

    def rollout_many(self, starts, frame_lists3, start_phase: float = 0.0):
        """Batched rollouts: starts (B, 3), B lists of frames [base, carton, goal]."""
        frames = [self.select_frames(f) for f in frame_lists3]
        if self.settings.method == "tpgmm":
            if start_phase:
                raise ReshelvingError("a TPGMM skill generates from the start only; re-planning part-way needs TPGP")
            return [self.model.rollout(np.asarray(s, float), f) for s, f in zip(starts, frames)]
        return self.model.rollout(np.asarray(starts, float), frames,
                                  variance_minimisation=self.settings.variance_minimisation, start_phase=start_phase)

    def with_settings(self, **changes) -> "ReshelvingSkill":
        """The same trained model with other generation settings (e.g. variance_minimisation=False:
        the risk term acts only at rollout time, so the paper's ablation needs no refit)."""
        import dataclasses

        return ReshelvingSkill(self.model, dataclasses.replace(self.settings, **changes), self.goals_local, self.info)

    def orientations(self, out, frames3, mode: str | None = None, hold=None) -> np.ndarray:
        """(T, 4) orientation commands for rollout `out` (extras of the most correlated point, Sec. V).

        "global": the matched point's recorded orientation as is (the paper's recipe).
        "frame": the matched point's orientation in each frame m, ``R_m^T R_WT``, mapped by
        frame m's rotation now, and blended with the relevance weights alpha_m(phi), as the
        positions are: the hand turns with the carton while the carton frame leads and with
        the goal while the goal frame leads, smoothly in between. For an object with a yaw
        symmetry (the carton's four side faces) the equivalent grasp closest to the matched
        global orientation over the steps that frame leads is used, one choice per rollout
        (`settings.yaw_symmetry_deg`: every quarter turn for the carton, every half for a box).
        hold: (T,) bool, steps that take the carton frame's orientation whichever frame leads
        there (`attractors`: the hand around the grasp point before it closes).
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
        if hold is not None and "carton" in self.frame_names:
            c = self.frame_names.index("carton")
            hold = np.asarray(hold, bool) & (best != c)
            if hold.any():  # (where the carton frame leads already, nothing changes)
                alpha = alpha.copy()
                alpha[hold] = np.eye(len(frames))[c]
                best = np.argmax(alpha, axis=1)
        per_frame = []
        for m, name in enumerate(self.frame_names):
            R_loc = _quat_to_matrix(out.extras[f"orientation_in_{name}"])
            R_m = frames[m].rotation
            sym = self.yaw_symmetry.get(name)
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
                   hover_dwell: float = 0.5, hover_clearance: float = 0.045, start_phase: float = 0.0,
                   grasp_radius: float = 0.10):
        """Offline generation (Sec. V): (AttractorSequence, RolloutResult) for the perceived frames.

        The first attractor is the TCP's current pose; orientation and gripper come from the
        most correlated training point at each step (`orientations`, `gripper_commands`).
        Gripper actions are blocking, as a Franka Hand's grasp/move actions: where the hand
        closes (opens), the attractor is held for `grasp_dwell` (`release_dwell`) seconds
        while the fingers move (`gripper_actions` says where), and before the fingers go down
        around the carton (the last step `hover_clearance` above the grasp point) the hand
        hovers `hover_dwell` seconds so it settles sideways. `contact_refinement` (s, default
        `settings.contact_refinement`; 0 turns it off) brings the path to the learned grasp
        and place points around those actions (`refine_contacts`). `start_phase`: generate the rest
        of the skill from a TCP pose reached at that progress (re-planning part-way). Before the
        hand closes, wherever it is within `grasp_radius` (m, horizontally) of the grasp point,
        its orientation is the carton frame's (`orientations`' ``hold``).

        The result carries, per attractor, the rollout step it came from (``out.attractor_step``) and
        that step's progress (``out.attractor_phase``), and the index where the hover before the
        grasp starts (``out.hover_attractor``, or None).
        """
        if contact_refinement is None:
            contact_refinement = self.settings.contact_refinement
        from robot.attractors import GRIPPER_CLOSED, GRIPPER_OPEN, AttractorSequence

        out = self.rollout(start_position, frames3, start_phase)
        if not out.extras:
            raise ReshelvingError(f"the {self.settings.method} rollout carries no orientation/gripper extras; "
                                  "execute a TPGP skill")
        if not out.reached_end:
            raise ReshelvingError(f"the rollout did not reach phi = 1 within {len(out)} steps (phi = "
                                  f"{out.phase[-1]:.2f}); the configuration is outside what the demos cover")
        P = np.asarray(out.positions, float)
        g = self.gripper_commands(out)
        actions = self.gripper_actions(P, g, frames3)
        hold = None
        if actions is not None:
            # around the grasp point the object's faces set the hand's yaw: where the relevance at the
            # hover, a standstill every frame predicts alike, hands the lead to another frame, the hand
            # would turn while its fingers go down around the object
            grasp = goals_global(self.goals_local, frames3)[0]
            hold = np.zeros(len(P), bool)
            hold[:actions[0] + 1] = np.linalg.norm(P[:actions[0] + 1, :2] - grasp[:2], axis=1) < grasp_radius
        q = self.orientations(out, frames3, orientation, hold=hold)
        q[0] = np.asarray(start_quaternion, float) / np.linalg.norm(start_quaternion)
        q = continuous_quaternions(q)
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
        else:
            idx = np.arange(len(P))
        seq = AttractorSequence(P, q, g, self.settings.rate_hz)
        out.attractor_step = idx
        out.attractor_phase = np.asarray(out.phase, float)[idx]
        out.hover_attractor = int(np.flatnonzero(idx == hover)[0]) if hover is not None else None
        return seq, out


# ------------------------------------------------------------------------------------------ the settings file
_MISSING = object()
_SAVE_AGAIN = "train and save the skill again (`tpgp reshelve --out DIR` writes both files)"
_EXTRA_WIDTHS = {"orientation": 4, "gripper_command": 1}   # what orientations() and gripper_commands() read


def _bad_setting(meta_path, what, value, expected) -> str:
    found = "no entry" if value is _MISSING else f"{type(value).__name__} {_short(value)}"
    return f"{meta_path}: {what} is {found}; expected {expected}. Fix the file or {_SAVE_AGAIN}"


def _short(value, n: int = 80) -> str:
    text = repr(value)
    return text if len(text) <= n else text[:n] + "..."


def _read_settings_file(path, meta_path) -> dict:
    """The parsed settings file of the skill at `path`, checked to be one `save` writes."""
    from skills import SkillFileError

    try:
        with open(meta_path, "rb") as f:
            raw = f.read()
    except FileNotFoundError:
        raise SkillFileError(f"{meta_path} does not exist; a re-shelving skill is saved as {path} plus that "
                             "settings file (write both with `tpgp reshelve --out DIR`)") from None
    except IsADirectoryError:
        raise SkillFileError(f"{meta_path} is a folder, not a settings file; {_SAVE_AGAIN}") from None
    except OSError as e:
        raise SkillFileError(f"{meta_path} could not be read ({e.strerror or e}); check the path and its "
                             "permissions") from None
    try:
        meta = json.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as e:
        raise SkillFileError(f"{meta_path} is not UTF-8 text (byte {e.start}); it is not a re-shelving skill "
                             f"settings file: {_SAVE_AGAIN}") from None
    except ValueError as e:   # json.JSONDecodeError, and numbers too long to convert
        raise SkillFileError(f"{meta_path} is not valid JSON ({e}); {_SAVE_AGAIN}") from None
    if not isinstance(meta, dict) or meta.get("format") != "tpgp.reshelving":
        raise SkillFileError(f"{meta_path} is not a re-shelving skill settings file (no \"format\": "
                             f"\"tpgp.reshelving\" object); {_SAVE_AGAIN}")
    version = meta.get("version", _MISSING)
    if type(version) is not int or version != 1:
        raise SkillFileError(_bad_setting(meta_path, "'version'", version, "1, the version this tpgp reads"))
    return meta


def _finite(value, lower: float, strict: bool) -> bool:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    try:
        x = float(value)
    except OverflowError:
        return False
    return math.isfinite(x) and (x > lower if strict else x >= lower)


def _settings_from_file(s, meta_path) -> "SkillSettings":
    """`SkillSettings` from the file's 'settings' object; a field it lacks keeps its default."""
    from dataclasses import fields

    from skills import SkillFileError

    def bad(name, expected):
        return SkillFileError(_bad_setting(meta_path, f"settings.{name}", s[name], expected))

    if not isinstance(s, dict):
        raise SkillFileError(_bad_setting(meta_path, "'settings'", s, "an object of re-shelving settings"))
    known = [f.name for f in fields(SkillSettings)]
    unknown = [k for k in s if k not in known]
    if unknown:
        raise SkillFileError(f"{meta_path}: unknown setting(s) {unknown}; a re-shelving skill has {known}. "
                             f"Fix the file or {_SAVE_AGAIN}")
    out = dict(s)
    if "frames" in s:
        frames = s["frames"]
        if (not isinstance(frames, list) or not frames or not all(isinstance(n, str) and n in FRAME_CHOICES
                                                                  for n in frames)
                or len(set(frames)) != len(frames)):
            raise bad("frames", f"a list of distinct names among {list(FRAME_CHOICES)}")
        out["frames"] = tuple(frames)
    if "orientation" in s and not (isinstance(s["orientation"], str) and s["orientation"] in ORIENTATIONS):
        raise bad("orientation", f"one of {list(ORIENTATIONS)}")
    if "method" in s and s["method"] != "tpgp":
        raise bad("method", "'tpgp' (only a TPGP skill is saved; the TPGMM baseline is refitted each time)")
    if "variance_minimisation" in s and not isinstance(s["variance_minimisation"], bool):
        raise bad("variance_minimisation", "true or false")
    if "rate_hz" in s:
        if not _finite(s["rate_hz"], 0.0, strict=True):
            raise bad("rate_hz", "a finite number of Hz > 0")
        out["rate_hz"] = float(s["rate_hz"])
    if "seed" in s and not (type(s["seed"]) is int and 0 <= s["seed"] <= 2**62):
        raise bad("seed", "a whole number in [0, 2**62]")
    if "contact_refinement" in s:
        if not _finite(s["contact_refinement"], 0.0, strict=False):
            raise bad("contact_refinement", "a finite number of seconds >= 0 (0 turns it off)")
        out["contact_refinement"] = float(s["contact_refinement"])
    if "tpgp_options" in s and not isinstance(s["tpgp_options"], dict):
        raise bad("tpgp_options", "an object of TPGP options")
    if "yaw_symmetry_deg" in s:
        if not _symmetry_ok(s["yaw_symmetry_deg"]):
            raise bad("yaw_symmetry_deg", "90 or 180 (degrees)")
        out["yaw_symmetry_deg"] = float(s["yaw_symmetry_deg"])
    return SkillSettings(**out)


def _symmetry_ok(value) -> bool:
    return not isinstance(value, bool) and isinstance(value, (int, float)) and value in (90, 180)


def _goals_from_file(g, meta_path) -> dict:
    """{"carton": (3,), "goal": (3,)} from the file's 'goals_local' object."""
    from skills import SkillFileError

    if not isinstance(g, dict):
        raise SkillFileError(_bad_setting(meta_path, "'goals_local'", g, 'an object {"carton": [x, y, z], '
                                          '"goal": [x, y, z]}'))
    unknown = [k for k in g if k not in ("carton", "goal")]
    if unknown:
        raise SkillFileError(f"{meta_path}: unknown goal(s) {unknown} in 'goals_local'; a re-shelving skill has "
                             f"['carton', 'goal']. Fix the file or {_SAVE_AGAIN}")
    out = {}
    for name in ("carton", "goal"):
        p = g.get(name, _MISSING)
        if not (isinstance(p, list) and len(p) == 3 and all(_finite(x, -math.inf, strict=True) for x in p)):
            raise SkillFileError(_bad_setting(meta_path, f"goals_local.{name}", p, "3 finite numbers (m, local to "
                                              f"the {name} frame)"))
        out[name] = np.array(p, float)
    return out


def _check_model(model, settings, path) -> None:
    """The TPGP file at `path` is a skill these settings can execute: 3-D, one local policy per
    frame, and the extras the orientation and gripper commands are read from."""
    from skills import SkillFileError

    frames = list(settings.frames)
    if model.dim != 3 or model.n_frames != len(frames):
        raise SkillFileError(f"{path} holds a {model.dim}-D skill over {model.n_frames} frame(s); its settings "
                             f"{path + META_SUFFIX} need a 3-D skill over the frames {frames}: keep the two files "
                             f"together as saved, or {_SAVE_AGAIN}")
    need = {**_EXTRA_WIDTHS, **{f"orientation_in_{n}": 4 for n in frames}}
    have = dict(zip(model.extra_names, model.extra_widths))
    wrong = [f"{k} ({v} wide)" for k, v in need.items() if have.get(k) != v]
    if wrong:
        raise SkillFileError(f"{path} lacks the extra(s) {wrong} a re-shelving skill generates its orientation and "
                             f"gripper commands from (it has {sorted(have)}); train it on demos recorded with "
                             f"robot.demonstrator: {_SAVE_AGAIN}")


def _runs(mask) -> list:
    """(start, end) index pairs, end exclusive, of the True runs of a boolean array."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    d = np.diff(m.astype(int))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist()))
