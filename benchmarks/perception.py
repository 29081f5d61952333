"""Benchmark: AprilTag frame poses from Drake-rendered images against the plant's ground truth.

    .venv/bin/python -m benchmarks.perception [--n 100] [--seed 0] [--no-panda] [--out FILE]

Samples `n` scene configurations (robot.scenario.sample_configuration, seeds drawn
from `--seed`), builds the scene with the tag decals and the Panda at its home
pose, renders every default camera (perception.cameras), runs
perception.frames.estimate_frames and compares each frame with the plant's
pose of its body. Prints JSON:

    detection_rate                   share of (configuration, frame) pairs estimated
    position_error_mm, rotation_error_deg   {median, p95, max} over all frames
    frames: {carton|goal: {detection_rate, position_error_mm, rotation_error_deg}}
    detect_ms {median, p95, cpu_median}, render_ms, estimate_ms {median}: per image / configuration
    targets: the issue's targets and whether each is met

Timings are wall-clock on this machine, where other processes share the CPUs;
detect_ms.cpu_median is the detector's CPU time, which their load does not inflate.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np
from tqdm import tqdm

from perception.cameras import default_camera_configs
from perception.errors import PerceptionError
from perception.frames import estimate_frames
from robot.render import RenderRig
from perception.tags import OBJECTS, TAG_LAYOUT
from robot.scenario import configured_directives, load_scenario, sample_configuration

BODY = {"carton": "carton", "goal": "goal_marker"}
TARGETS = {"detection_rate_min": 0.99, "position_median_mm_max": 1.0, "position_p95_mm_max": 5.0,
           "rotation_median_deg_max": 0.3, "rotation_max_deg_max": 3.0, "detect_median_ms_max": 5.0}


def stats(values) -> dict:
    v = np.asarray(values, float)
    if v.size == 0:
        return {"median": None, "p95": None, "max": None, "n": 0}
    return {"median": float(np.median(v)), "p95": float(np.percentile(v, 95)), "max": float(v.max()),
            "n": int(v.size)}


def rotation_error_deg(R_est: np.ndarray, R_true: np.ndarray) -> float:
    c = (np.trace(R_est.T @ R_true) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def run(n: int, seed: int, *, panda: bool = True) -> dict:
    scenario = load_scenario()
    configs = default_camera_configs()
    seeds = np.random.default_rng(seed).integers(0, 2**31 - 1, size=n)
    pos = {o: [] for o in OBJECTS}
    rot = {o: [] for o in OBJECTS}
    ok = {o: 0 for o in OBJECTS}
    failures, detect_ms, detect_cpu_ms, render_ms, estimate_ms = [], [], [], [], []
    tags_seen = {s.tag_id: 0 for s in TAG_LAYOUT}
    for s in tqdm(seeds, desc="configurations", file=sys.stderr):
        config = sample_configuration(int(s), scenario)
        rig = RenderRig(configured_directives(scenario, config), configs,
                        panda_q=scenario.q0 if panda else None)
        images = rig.render()
        render_ms += list(rig.last_render_ms.values())
        timings: dict = {}
        t0 = time.perf_counter()
        try:
            frames, detections = estimate_frames(images, rig.views, timings=timings)
        except PerceptionError as e:
            failures.append({"seed": int(s), "error": type(e).__name__, "message": str(e)})
            # Still score the objects that can be estimated alone.
            frames = []
            for o in OBJECTS:
                try:
                    (f,), _ = estimate_frames(images, rig.views, objects=(o,))
                    frames.append(f)
                except PerceptionError:
                    frames.append(None)
            detections = []
        estimate_ms.append(1e3 * (time.perf_counter() - t0))
        detect_ms += [t["detect_ms"] for t in timings.values()]
        detect_cpu_ms += [t["detect_cpu_ms"] for t in timings.values()]
        for d in detections:
            if d.tag_id in tags_seen:
                tags_seen[d.tag_id] += 1
        for o, f in zip(OBJECTS, frames):
            if f is None:
                continue
            X = rig.body_pose(BODY[o])
            ok[o] += 1
            pos[o].append(1e3 * float(np.linalg.norm(f.origin - X.translation())))
            rot[o].append(rotation_error_deg(f.rotation, X.rotation().matrix()))
    all_pos = sum(pos.values(), [])
    all_rot = sum(rot.values(), [])
    result = {
        "n": n, "seed": seed, "panda_at_home": panda,
        "cameras": [c.name for c in configs], "image_size": [configs[0].width, configs[0].height],
        "detection_rate": sum(ok.values()) / (n * len(OBJECTS)),
        "position_error_mm": stats(all_pos),
        "rotation_error_deg": stats(all_rot),
        "frames": {o: {"detection_rate": ok[o] / n, "position_error_mm": stats(pos[o]),
                       "rotation_error_deg": stats(rot[o])} for o in OBJECTS},
        "detect_ms": {"median": float(np.median(detect_ms)), "p95": float(np.percentile(detect_ms, 95)),
                      "cpu_median": float(np.median(detect_cpu_ms)),
                      "per": "1280x720 image (decode + corners, pupil-apriltags, 1 thread, quad_decimate 4); "
                             "median and p95 are wall clock, cpu_median is this process's CPU time"},
        "render_ms": {"median": float(np.median(render_ms)), "per": "image (RenderEngineVtk)"},
        "estimate_ms": {"median": float(np.median(estimate_ms)),
                        "per": "configuration (all cameras: grey, detect, IPPE, fuse)"},
        "tag_detections": {str(k): v for k, v in tags_seen.items()},
        "failures": failures[:20],
        "n_failures": len(failures),
        "cpu_note": f"{os.cpu_count()} CPU cores shared with other processes; load average at the end "
                    f"{os.getloadavg()[0]:.1f}",
    }
    p, r = result["position_error_mm"], result["rotation_error_deg"]
    result["targets"] = {
        **TARGETS,
        "met": {
            "detection_rate": result["detection_rate"] >= TARGETS["detection_rate_min"],
            "position_median": p["median"] is not None and p["median"] <= TARGETS["position_median_mm_max"],
            "position_p95": p["p95"] is not None and p["p95"] <= TARGETS["position_p95_mm_max"],
            "rotation_median": r["median"] is not None and r["median"] <= TARGETS["rotation_median_deg_max"],
            "rotation_max": r["max"] is not None and r["max"] <= TARGETS["rotation_max_deg_max"],
            "detect_ms": result["detect_ms"]["median"] <= TARGETS["detect_median_ms_max"],
            "detect_cpu_ms": result["detect_ms"]["cpu_median"] <= TARGETS["detect_median_ms_max"],
        },
    }
    return result


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--n", type=int, default=100, help="number of sampled configurations (default 100)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the configuration draws (default 0)")
    parser.add_argument("--no-panda", action="store_true", help="leave the Panda out of the scene")
    parser.add_argument("--out", type=pathlib.Path, help="also write the JSON to this file")
    args = parser.parse_args(argv)
    if args.n < 1:
        parser.error(f"--n {args.n}: need at least one configuration")
    result = run(args.n, args.seed, panda=not args.no_panda)
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")
        print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
