"""Check every attractor with Drake's InverseKinematics before it is executed.

The impedance controller tracks whatever it is given, so an attractor the arm
cannot reach, or can reach only through the table or the shelf, would be
tracked blindly. :func:`check_attractors` solves one IK problem per attractor
(TCP position and orientation within tolerances, joint limits, and, when a
scene is given, a minimum distance between the moving Panda links and the
static scene geometry), each warm-started from the previous solution, and
raises :class:`UnreachableAttractorError` naming the first attractor that
fails. Free bodies (the carton) are not obstacles here: the fingers touch it
by design.

Speed: each attractor is first solved without the distance constraint; only
when the solution comes closer than ``clearance`` to the scene is it solved
again with Drake's ``MinimumDistanceLowerBoundConstraint``. Repeated
attractors reuse the previous solution.
"""
from __future__ import annotations

import numpy as np

from robot.attractors import AttractorError, AttractorSequence
from robot.panda import ARM_JOINTS, FINGER_JOINTS, FINGER_UPPER, MODEL_INSTANCE_NAME, Q_HOME, TCP_FRAME

__all__ = ["UnreachableAttractorError", "check_attractors"]


class UnreachableAttractorError(AttractorError):
    """An attractor cannot be reached within the joint limits, or only by colliding with the scene."""

    def __init__(self, index: int, message: str):
        super().__init__(message)
        self.index = int(index)


_ARM_CACHE: dict = {}


def _arm_alone():
    """A 7-dof Panda on its own (fingers welded), cached per process."""
    if "plant" not in _ARM_CACHE:
        from pydrake.multibody.plant import MultibodyPlant

        from robot.panda import add_panda

        plant = MultibodyPlant(time_step=0.0)
        panda = add_panda(plant, arm_only=True)
        plant.Finalize()
        _ARM_CACHE.update(plant=plant, panda=panda)
    plant = _ARM_CACHE["plant"]
    return None, plant, plant.CreateDefaultContext(), _ARM_CACHE["panda"]


def check_attractors(
    sequence,
    scene=None,
    *,
    q_seed=None,
    position_tolerance: float = 5e-3,
    orientation_tolerance: float = 0.05,
    clearance: float = 0.005,
    progress: bool = False,
) -> np.ndarray:
    """Solve IK for every attractor; return the arm joint solutions ``(T, 7)`` (rad).

    Args:
        sequence: the :class:`~robot.attractors.AttractorSequence`.
        scene: None (the arm alone: reachability and joint limits only), or a station-like object
            with attributes ``diagram``, ``plant``, ``panda`` (ModelInstanceIndex) and ``context``
            (the root context of a diagram holding the plant and its SceneGraph; the scene's current
            state, e.g. the carton's pose, is used, and the context itself is not changed).
            For convenience the two positional arguments may also come as ``(scene, sequence)``.
        q_seed: (7,) initial guess for the first attractor (default: the scene's current arm
            configuration, or ``Q_HOME`` without a scene).
        position_tolerance: m, per axis, of the TCP position.
        orientation_tolerance: rad, angle between the TCP orientation and the attractor's.
            The defaults (5 mm, 0.05 rad) lie below what the impedance controller tracks anyway
            (on re-shelving trials the TCP follows the streamed attractors with a median error of
            8 mm and 0.07-0.13 rad), so an attractor the arm reaches within them is executed as well
            as any other; one that lies a hair outside the workspace (1 mm and 1 deg past the fully
            stretched arm, seen on a far carton) is not refused. Tighten them for stiffer gains.
        clearance: m, least distance between the moving Panda geometry and the static scene
            geometry (table, shelf, floor), with the fingers at the commanded width.
        progress: show a tqdm bar.

    Raises:
        AttractorError: ``sequence`` is not an AttractorSequence.
        UnreachableAttractorError: with ``.index`` of the first attractor that cannot be reached,
            or only by coming closer than ``clearance`` to the scene.
    """
    if not isinstance(sequence, AttractorSequence) and isinstance(scene, AttractorSequence):
        sequence, scene = scene, sequence
    if not isinstance(sequence, AttractorSequence):
        raise AttractorError(f"check_attractors needs an AttractorSequence, got {type(sequence).__name__}")
    for name, val in (("position_tolerance", position_tolerance), ("orientation_tolerance", orientation_tolerance)):
        if not np.isfinite(val) or val <= 0:
            raise AttractorError(f"{name} must be a finite number > 0, got {val}")
    if not np.isfinite(clearance) or clearance < 0:
        raise AttractorError(f"clearance must be a finite number >= 0 m, got {clearance}")
    return _Checker(scene, position_tolerance, orientation_tolerance, clearance).run(sequence, q_seed, progress)


class _Checker:
    def __init__(self, scene, pos_tol, rot_tol, clearance):
        from pydrake.math import RigidTransform  # noqa: F401  (pydrake import check)

        if scene is None:
            diagram, plant, plant_context, panda = _arm_alone()
            root = None
        else:
            for attr in ("diagram", "plant", "panda", "context"):
                if not hasattr(scene, attr):
                    raise AttractorError(
                        f"the scene given to check_attractors has no attribute {attr!r}; pass a station "
                        "(diagram, plant, panda, context) or None"
                    )
            diagram, plant, panda = scene.diagram, scene.plant, scene.panda
            root = scene.context.Clone()
            plant_context = plant.GetMyContextFromRoot(root)
        self.plant, self.context, self.panda, self.root, self.diagram = plant, plant_context, panda, root, diagram
        self.pos_tol, self.rot_tol, self.clearance = float(pos_tol), float(rot_tol), float(clearance)
        self.arm_idx = np.array([plant.GetJointByName(n, panda).position_start() for n in ARM_JOINTS])
        self.finger_idx = []
        if plant.HasJointNamed(FINGER_JOINTS[0], panda) and plant.GetJointByName(FINGER_JOINTS[0], panda).num_positions() == 1:
            self.finger_idx = [plant.GetJointByName(n, panda).position_start() for n in FINGER_JOINTS]
        self.q_now = plant.GetPositions(plant_context).copy()
        # Held fixed below, a free body's quaternion must be unit to the solver's tolerance: after
        # seconds of simulation it has drifted by ~1e-6, which the unit-quaternion constraint refuses.
        for b in plant.GetFloatingBaseBodies():
            k = plant.get_body(b).floating_positions_start()
            self.q_now[k:k + 4] /= np.linalg.norm(self.q_now[k:k + 4])
        self.tcp = plant.GetFrameByName(TCP_FRAME, panda)
        self.W = plant.world_frame()
        self.with_scene = root is not None and plant.geometry_source_is_registered()
        if self.with_scene:
            self._prepare_distance_queries()

    # ---------------------------------------------------------------- distances
    def _prepare_distance_queries(self):
        """Filter, in this context only, every pair that is not (moving Panda link, static geometry)."""
        from pydrake.geometry import CollisionFilterDeclaration, GeometrySet

        from pydrake.multibody.tree import BodyIndex

        plant = self.plant
        query_port = plant.get_geometry_query_input_port()
        # The SceneGraph feeding this plant.
        scene_graph = None
        for sys in self.diagram.GetSystems():
            if sys.__class__.__name__.startswith("SceneGraph"):
                scene_graph = sys
                break
        if scene_graph is None:
            self.with_scene = False
            return
        sg_context = scene_graph.GetMyMutableContextFromRoot(self.root)
        inspector = scene_graph.model_inspector()
        panda_bodies = [plant.get_body(b) for b in plant.GetBodyIndices(self.panda)]
        panda_geoms, free_geoms, static_geoms = [], [], []
        for body in panda_bodies:
            panda_geoms += plant.GetCollisionGeometriesForBody(body)
        panda_set = set(panda_geoms)
        for i in range(plant.num_bodies()):
            body = plant.get_body(BodyIndex(i))
            geoms = plant.GetCollisionGeometriesForBody(body)
            if not geoms or body.model_instance() == self.panda:
                continue
            if _is_static(plant, body):
                static_geoms += geoms
            else:
                free_geoms += geoms
        # Geometry not registered through the plant (anchored to the world directly) is static too.
        static_geoms += [g for g in plant.GetCollisionGeometriesForBody(plant.world_body()) if g not in static_geoms]
        manager = scene_graph.collision_filter_manager(sg_context)
        everything = GeometrySet(panda_geoms + free_geoms + static_geoms)
        if free_geoms:
            manager.Apply(CollisionFilterDeclaration().ExcludeBetween(GeometrySet(free_geoms), everything))
        if static_geoms:
            manager.Apply(CollisionFilterDeclaration().ExcludeWithin(GeometrySet(static_geoms)))
        # The Panda's base stands on the table: its welded link0 is no obstacle check.
        base = plant.GetBodyByName("panda_link0", self.panda)
        base_geoms = plant.GetCollisionGeometriesForBody(base)
        if base_geoms:
            manager.Apply(CollisionFilterDeclaration().ExcludeBetween(GeometrySet(base_geoms), everything))
        self.scene_graph, self.sg_context = scene_graph, sg_context
        self.panda_geoms = panda_set
        self.inspector = inspector
        self.query_port = query_port

    def _closest(self, q_full):
        """(distance, 'link vs obstacle') of the nearest allowed pair at q_full."""
        self.plant.SetPositions(self.context, q_full)
        query = self.query_port.Eval(self.context)
        pairs = query.ComputeSignedDistancePairwiseClosestPoints(self.clearance + 0.05)
        best, what = np.inf, ""
        for p in pairs:
            if p.distance < best:
                best = p.distance
                a, b = p.id_A, p.id_B
                if b in self.panda_geoms:
                    a, b = b, a
                what = f"{self.inspector.GetName(a)} vs {self.inspector.GetName(b)}"
        return best, what

    # ---------------------------------------------------------------- solving
    def run(self, seq: AttractorSequence, q_seed, progress: bool) -> np.ndarray:
        from pydrake.common.eigen_geometry import Quaternion
        from pydrake.math import RotationMatrix

        T = len(seq)
        if q_seed is None:
            q_seed = self.q_now[self.arm_idx] if self.root is not None else Q_HOME
        q_seed = np.asarray(q_seed, dtype=float)
        if q_seed.shape != (7,) or not np.all(np.isfinite(q_seed)):
            raise AttractorError(f"q_seed must be 7 finite joint angles, got {q_seed}")
        out = np.empty((T, 7))
        q_prev = q_seed.copy()
        key_prev = None
        it = range(T)
        if progress:
            from tqdm import tqdm

            it = tqdm(it, desc="checking attractors (IK)", unit="attractor")
        for k in it:
            p = seq.positions[k]
            quat = seq.quaternions[k]
            width = float(seq.gripper[k])
            key = (tuple(p), tuple(quat), width)
            if key == key_prev:
                out[k] = out[k - 1]
                continue
            R = RotationMatrix(Quaternion(quat))
            q_full = self._full(q_prev, width)
            q_sol, ok, why = self._solve(p, R, q_full, with_distance=False)
            if ok and self.with_scene:
                d, what = self._closest(q_sol)
                if d < self.clearance:
                    q_sol, ok, why = self._solve(p, R, q_sol, with_distance=True)
                    if ok:
                        d, what = self._closest(q_sol)
                        if d < self.clearance - 1e-4:
                            ok, why = False, f"its closest pose leaves {d * 1000:.1f} mm between {what}"
                    else:
                        why = (
                            f"no solution keeps {self.clearance * 1000:.1f} mm from the table and shelf "
                            f"(the nearest solution has {d * 1000:.1f} mm between {what})"
                        )
            elif not ok:
                why += self._nearest(p, R, self._full(q_prev, width))
            if not ok:
                raise UnreachableAttractorError(
                    k,
                    f"attractor {k} of {T} (p_WT = {np.round(p, 4).tolist()} m, quaternion wxyz = "
                    f"{np.round(quat, 4).tolist()}) is unreachable: {why}; move it inside the Panda's workspace "
                    "or away from the table and shelf",
                )
            out[k] = q_sol[self.arm_idx]
            q_prev = out[k]
            key_prev = key
        return out

    def _nearest(self, p, R, q_guess) -> str:
        """How far the nearest pose the arm reaches (joint limits only) is from (p, R): for the message."""
        from pydrake.solvers import Solve

        best = None
        for guess in (q_guess, self._full(Q_HOME, 0.0)):
            ik, q, prog = self._arm_ik(guess)
            ik.AddPositionCost(self.tcp, np.zeros(3), self.W, p, 100.0 * np.eye(3))
            ik.AddOrientationCost(self.tcp, _identity(), self.W, R, 0.1)
            prog.SetInitialGuess(q, guess)
            result = Solve(prog)
            if not result.is_success():
                continue
            self.plant.SetPositions(self.context, result.GetSolution(q))
            X = self.plant.CalcRelativeTransform(self.context, self.W, self.tcp)
            dp = float(np.linalg.norm(X.translation() - p))
            da = float(R.InvertAndCompose(X.rotation()).ToAngleAxis().angle())
            if best is None or dp + 0.1 * da < best[0] + 0.1 * best[1]:
                best = (dp, da)
        if best is None:
            return ""
        return (f" (the nearest pose the arm reaches is {best[0] * 1000:.1f} mm and {np.degrees(best[1]):.1f} deg "
                f"from it; tolerances {self.pos_tol * 1000:.1f} mm per axis, {self.rot_tol:.3f} rad)")

    def _full(self, q_arm, width):
        q = self.q_now.copy()
        q[self.arm_idx] = q_arm
        if self.finger_idx:
            q[self.finger_idx] = min(max(width / 2.0, 0.0), FINGER_UPPER)
        return q

    def _arm_ik(self, q_hold):
        """An InverseKinematics over the arm joints (limits on), every other position held at q_hold."""
        from pydrake.multibody.inverse_kinematics import InverseKinematics

        ik = InverseKinematics(self.plant, self.context, with_joint_limits=True)
        q, prog = ik.q(), ik.get_mutable_prog()
        fixed = np.setdiff1d(np.arange(self.plant.num_positions()), self.arm_idx)
        if fixed.size:
            prog.AddBoundingBoxConstraint(q_hold[fixed], q_hold[fixed], q[fixed])
        return ik, q, prog

    def _solve(self, p, R, q_guess, with_distance: bool):
        from pydrake.solvers import Solve

        ik, q, prog = self._arm_ik(q_guess)
        tol = self.pos_tol
        ik.AddPositionConstraint(self.tcp, np.zeros(3), self.W, p - tol, p + tol)
        ik.AddOrientationConstraint(self.tcp, _identity(), self.W, R, self.rot_tol)
        if with_distance:
            ik.AddMinimumDistanceLowerBoundConstraint(self.clearance, 0.02)
        arm_q = q[self.arm_idx]
        prog.AddQuadraticErrorCost(np.eye(7), q_guess[self.arm_idx], arm_q)
        prog.SetInitialGuess(q, q_guess)
        result = Solve(prog)
        if not result.is_success():
            # A second start from the home posture before giving up.
            if not with_distance:
                q_mid = q_guess.copy()
                q_mid[self.arm_idx] = Q_HOME
                prog.SetInitialGuess(q, q_mid)
                result = Solve(prog)
            if not result.is_success():
                return q_guess, False, f"IK found no joint configuration within the joint limits ({result.get_solution_result().name})"
        return result.GetSolution(q), True, ""


def _identity():
    from pydrake.math import RotationMatrix

    return RotationMatrix()


def _is_static(plant, body) -> bool:
    """True when ``body`` is welded (directly or through other welds) to the world."""
    world = plant.world_body()
    b = body
    for _ in range(plant.num_bodies()):
        if b.index() == world.index():
            return True
        joint = _inboard_joint(plant, b)
        if joint is None:
            return False
        if joint.num_velocities() != 0:
            return False
        b = joint.parent_body()
    return False


def _inboard_joint(plant, body):
    for i in range(plant.num_joints()):
        from pydrake.multibody.tree import JointIndex

        j = plant.get_joint(JointIndex(i))
        if j.child_body().index() == body.index():
            return j
    return None
