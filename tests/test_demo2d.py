import json

import pytest

from tpgp.cli import main


def test_demo2d_writes_metrics_and_figures(tmp_path, capsys):
    out, js = tmp_path / "out", tmp_path / "m.json"
    rc = main(["demo2d", "--task", "two-frame", "--out", str(out), "--json", str(js), "--demos", "4",
               "--relevance-demos", "2", "--test", "3", "--set", "iterations=20", "--set", "relevance_iterations=20",
               "--set", "n_inducing=24"])
    assert rc == 0
    metrics = json.loads(js.read_text())
    assert 0.0 <= metrics["both_goals_rate"] <= 1.0
    assert len(metrics["goal_distance"]) == 2 and metrics["frechet"] > 0
    printed = capsys.readouterr().out
    assert "both_goals_rate" in printed and str(js) in printed
    for name in ["fig3_alignment", "fig4_policy_field", "fig5_train_rollouts", "fig6_test_rollouts", "fig7_relevance"]:
        png = out / f"{name}.png"
        assert png.exists() and png.stat().st_size > 5000 and str(png) in printed
    assert (out / "skill.pt").exists() and (out / "demos.npz").exists()


def test_demo2d_rejects_bad_counts(tmp_path, capsys):
    assert main(["demo2d", "--out", str(tmp_path), "--demos", "1"]) == 2
    assert "tpgp demo2d: error: need --demos >= 2" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["demo2d", "--task", "nine-frame", "--out", str(tmp_path)])
