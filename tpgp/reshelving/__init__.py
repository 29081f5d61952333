"""Re-shelving, end to end: demonstrations in simulation, TPGP in 3-D, execution on the simulated Panda.

The pipeline of `tpgp reshelve` (Sec. V of the paper), every step through the
public API:

1. **Record** demonstrations with the simulated kinesthetic demonstrator
   (`robot.demonstrator.Demonstrator`): frames from perception before each
   demo, TCP position / orientation / gripper at a fixed rate; saved as a
   `skills` demonstration set (`.npz`, the schema of `skills.demos`).
2. **Fit** TPGP in 3-D with the robot base, the carton and the goal as frames
   (``frames=("base", "carton", "goal")``, the default: without the base frame the
   lift-and-carry, led by the carton frame, turns with the carton's yaw and leaves
   the Panda's reach; `docs/benchmarks.md`).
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
weights, like the positions; copied in global coordinates the hand would
close on the carton's edges (`docs/benchmarks.md` has the measured yaw errors).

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

from tpgp.report import write_json

from .base import (FRAME_CHOICES, GRIPPER_THRESHOLD, MAX_INDEX, META_SUFFIX, ORIENTATIONS, SUCCESS_POSITION_TOL,
                   SUCCESS_TILT_TOL_DEG, YAW_SYMMETRY, ReshelvingError, configuration_seed)
from .parallel import LocalPool, RayPool, Task, Worker, WorkerPool, run_tasks, trial_task
from .pipeline import PipelineOptions, run_pipeline
from .recording import StoredDemo, record_demonstrations, record_policy_and_relevance
from .report import format_summary, plot_relevance, plot_trajectories, summarise_metrics, train_metrics
from .rotations import _matrix_to_quat, _quat_to_matrix, _rz, continuous_quaternions, smooth_quaternions  # noqa: F401
from .skill import (ReshelvingSkill, SkillSettings, demo_goals_local, goals_global, training_demonstrations)
from .runlog import ResultLog
from .trial import TrialResult, check_attractors_ik, frames_to_json, perceive_configuration, run_trial

__all__ = [
    "FRAME_CHOICES", "GRIPPER_THRESHOLD", "MAX_INDEX", "META_SUFFIX", "ORIENTATIONS", "SUCCESS_POSITION_TOL", "SUCCESS_TILT_TOL_DEG",
    "YAW_SYMMETRY", "ReshelvingError", "configuration_seed", "PipelineOptions", "run_pipeline", "StoredDemo",
    "record_demonstrations", "record_policy_and_relevance", "format_summary", "plot_relevance", "plot_trajectories",
    "summarise_metrics", "train_metrics", "continuous_quaternions", "smooth_quaternions", "ReshelvingSkill",
    "SkillSettings", "demo_goals_local", "goals_global", "training_demonstrations", "TrialResult",
    "check_attractors_ik", "frames_to_json", "perceive_configuration", "run_trial", "LocalPool", "RayPool", "Task",
    "Worker", "WorkerPool", "run_tasks", "trial_task", "ResultLog", "write_json",
]
