"""benchmarks/context_model.py: the linear context diagnostic of issue 3."""

import json

import numpy as np
import pytest

from conftest import load_benchmark
from skills import tasks
from skills.frames import Frame
from skills.metrics import frechet_distance


def test_context_features_are_relative_poses():
    cm = load_benchmark("context_model")
    frames = [Frame.from_angle([2.0, 0.0], np.pi / 2), Frame.from_angle([2.0, 3.0], 0.0)]
    c = cm.context([0.0, 0.0], frames, 0)
    # start at (-2, 0) globally from frame 0 -> (0, 2) in its axes; frame 1 at (3, 0) with its x-axis along -y
    np.testing.assert_allclose(c, [0.0, 2.0, 3.0, 0.0, 0.0, -1.0], atol=1e-12)


def test_more_demos_bring_the_model_closer_to_the_expert():
    """The model only averages what the demos show: more demos of the two-frame task
    give a path closer to the expert (the point of the diagnostic), and its output
    is a full path from near the start to near the last goal."""
    cm = load_benchmark("context_model")
    configs = tasks.sample_configurations("two-frame", 8, 123)
    err = {}
    for n in (8, 60):
        model = cm.LinearContextModel(tasks.generate("two-frame", n, 7), ridge=1.0)
        paths = [model.rollout(c.start, c.frames).positions for c in configs]
        err[n] = np.mean([frechet_distance(p, tasks.expert_trajectory("two-frame", c.start, c.frames))
                          for p, c in zip(paths, configs)])
        assert all(np.all(np.isfinite(p)) for p in paths)
    assert err[60] < err[8]
    assert np.linalg.norm(paths[0][-1] - configs[0].goals[-1]) < 0.3


def test_cli_prints_json_and_rejects_bad_arguments(capsys):
    cm = load_benchmark("context_model")
    assert cm.main(["--task", "two-frame", "--demos", "4", "--seeds", "0", "--test", "2"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [(r["seed"], r["demos"]) for r in out["runs"]] == [(0, 4)]
    assert np.isfinite(out["runs"][0]["frechet_mean"])
    for bad in (["--ridge", "0"], ["--demos", "1"], ["--demos", "x"], ["--test", "0"]):
        with pytest.raises(SystemExit):
            cm.main(["--task", "two-frame", *bad])
        assert "error" in capsys.readouterr().err
