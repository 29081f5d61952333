"""`tpgp reshelve` end to end, as short as it gets: 2 + 1 demos, one trial.

Checks the pipeline's contracts, not its success rate (two demos are too few
to re-shelve reliably; the study measures that): the files it writes, the JSON
fields, frames from perception, attractors checked with IK, and that a saved
skill is reused without recording or training.
"""

import json
import os

import numpy as np
import pytest

from robot.demonstrator import EXTRA_NAMES, FRAME_NAMES
from skills import load_demonstrations

SMALL = dict(iterations=60, n_inducing=32, relevance_iterations=80, relevance_inducing=12)


@pytest.mark.slow
def test_reshelve_end_to_end(tmp_path):
    from tpgp.reshelving import PipelineOptions, ReshelvingSkill, format_summary, run_pipeline

    out = tmp_path / "reshelve"
    report = run_pipeline(PipelineOptions(demos=2, relevance_demos=1, trials=1, seed=0, out=str(out), jobs=1,
                                          progress=False, tpgp_options=SMALL), log=lambda *_: None)
    files = report["files"]
    for key in ("demos", "relevance_demos", "skill", "skill_settings", "trajectories_plot", "relevance_plot",
                "recording", "json"):
        assert os.path.isfile(files[key]), key
    assert os.path.getsize(files["recording"]) > 10_000

    # the JSON report
    with open(files["json"]) as f:
        data = json.load(f)
    assert data["n_trials"] == 1 and len(data["trials"]) == 1
    assert data["success_rate"] in (0.0, 1.0)
    trial = data["trials"][0]
    for key in ("seed", "success", "position_error", "tilt_deg", "failure_reason"):
        assert key in trial
    assert isinstance(trial["success"], bool)
    assert (trial["failure_reason"] is None) == trial["success"]
    assert trial["position_error"] is not None and trial["tilt_deg"] is not None
    # frames came from perception: close to the ground truth, but measured
    assert trial["frames_source"] == "perception"
    assert all(0.0 < e < 5.0 for e in trial["perception_error_mm"])
    # every attractor was checked with IK before execution (or the check itself is the failure)
    assert trial["ik_checked"] or "Unreachable" in (trial["failure_reason"] or "")
    assert trial["n_attractors"] > 50
    m = data["metrics"]
    assert m["units"] == "cm"
    for split in ("train", "test"):
        assert len(m["goal_distance"][split]) == 2
        assert np.isfinite(m["frechet"][split])
    assert data["skill"]["frames"] == ["base", "carton", "goal"] and data["skill"]["orientation"] == "frame"
    assert "success rate: " in format_summary(report)

    # the demonstration files are a skills demo set with the recorded extras
    demos, names = load_demonstrations(files["demos"], return_names=True)
    assert tuple(names) == FRAME_NAMES and len(demos) == 2
    assert sorted(demos[0].extras) == sorted(EXTRA_NAMES)
    assert demos[0].dt == pytest.approx(0.05)

    # a saved skill is reused: nothing recorded, nothing trained
    skill = ReshelvingSkill.load(files["skill"])
    assert skill.info["n_policy_demos"] == 2
    again = run_pipeline(PipelineOptions(skill=files["skill"], trials=0, out=str(tmp_path / "again"), jobs=1,
                                         progress=False), log=lambda *_: None)
    assert "demos" not in again["files"] and "record_s" not in again["timings"] and "fit_s" not in again["timings"]
    assert again["metrics"]["frechet"]["train"] == pytest.approx(m["frechet"]["train"])
