"""`tpgp scene`: the scripted pick-and-place succeeds, reports JSON and records HTML; bad input fails clearly."""

import json

import pytest

from tpgp.cli import main


def test_corrupt_scenario_fails_clearly(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("directives: [ {add_model: {name: x\n")
    assert main(["scene", "--scenario", str(bad)]) == 2
    assert "could not be read" in capsys.readouterr().err


def test_missing_scenario_fails_clearly(tmp_path, capsys):
    assert main(["scene", "--scenario", str(tmp_path / "none.yaml")]) == 2
    assert "does not exist" in capsys.readouterr().err


@pytest.mark.slow
def test_scene_succeeds_on_nine_of_ten_seeds(tmp_path, capsys):
    """Seed 0 through the command (JSON and HTML recording), seeds 1-9 in the same process."""
    from robot.scenario import load_scenario
    from robot.scripted import run_scripted_episode

    out, html = tmp_path / "scene.json", tmp_path / "scene.html"
    code = main(["scene", "--seed", "0", "--json", str(out), "--record", str(html)])
    report = json.loads(out.read_text())
    assert set(report) >= {"success", "position_error", "tilt_deg", "sim_time", "wall_time", "real_time_factor"}
    assert code == (0 if report["success"] else 1)
    assert report["sim_time"] > 5 and report["wall_time"] > 0
    assert report["real_time_factor"] == pytest.approx(report["sim_time"] / report["wall_time"])
    text = html.read_text()
    assert text.startswith("<!DOCTYPE html>") or "<html" in text[:500]
    assert html.stat().st_size < 10e6
    # Meshcat's standalone HTML replays base64 msgpack commands: the attractors and the animation are in them.
    import base64
    import re

    commands = [base64.b64decode(b) for b in re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", text)]
    assert any(b"set_animation" in c for c in commands)
    assert any(b"/attractors/" in c for c in commands)
    assert "wrote" in capsys.readouterr().out

    successes = [report["success"]]
    scenario = load_scenario()
    for seed in range(1, 10):
        result, log, plan, station = run_scripted_episode(scenario, seed)
        successes.append(result.success)
        if result.success:
            assert result.position_error <= 0.02 and result.tilt_deg <= 10 and result.released
    assert sum(successes) >= 9, f"successes per seed: {successes}"


def test_attractors_are_drawn_in_meshcat():
    import numpy as np

    from robot.attractors import AttractorSequence
    from robot.visualization import draw_attractors, start_meshcat

    meshcat = start_meshcat()
    assert meshcat.web_url().startswith("http://localhost:")
    seq = AttractorSequence(np.random.default_rng(0).uniform(0, 0.5, (20, 3)), np.tile([0, 1.0, 0, 0], (20, 1)),
                            np.r_[np.full(10, 0.08), np.zeros(10)])
    draw_attractors(meshcat, seq)
    for path in ("/attractors/open", "/attractors/closed", "/attractors/path"):
        assert meshcat.HasPath(path), path
