"""The evaluation suite: its task families, the TPGP presets and `tpgp suite`."""

import json

import numpy as np
import pytest

from skills.config import apply_overrides, load_preset, preset_names
from skills.errors import SkillError, SkillFileError
from skills.families import FAMILIES, PathFamily, PathSpec, family, goal_points, trajectory
from skills.metrics import goal_distances
from skills.suite import markdown_table, run_suite
from tpgp.cli import main

SYNTHETIC = [n for n, f in FAMILIES.items() if f.kind == "synthetic"]
TINY = {"iterations": 15, "relevance_iterations": 15, "n_inducing": 16, "relevance_inducing": 8}


def test_the_suite_has_the_paper_tasks_four_other_structures_and_recorded_data():
    assert {"two-frame", "three-frame"} <= set(SYNTHETIC) and len(SYNTHETIC) >= 6
    specs = {FAMILIES[n].spec for n in SYNTHETIC}
    assert len(specs) == len(SYNTHETIC)   # no two families share a structure
    assert {"reach-target", "tp-hmm-reg"} <= set(FAMILIES)


@pytest.mark.parametrize("name", SYNTHETIC)
def test_synthetic_problems_are_seeded_and_the_expert_passes_the_goals(name):
    fam = family(name)
    a, b = fam.problems("validation", quick=True), fam.problems("validation", quick=True)
    for pa, pb in zip(a, b):
        for da, db in zip(pa.demos, pb.demos):
            np.testing.assert_array_equal(da.positions, db.positions)
    assert not set(fam.validation_seeds) & set(fam.test_seeds)
    test = fam.problems("test")
    assert len(test) == len(fam.test_seeds) and all(len(p.cases) == fam.test_cases for p in test)
    for p in test:
        assert len(p.demos) == fam.n_demos and all(np.all(np.isfinite(d.positions)) for d in p.demos)
        for c in p.cases:
            assert len(c.frames) == len(c.goals)
            assert np.all(goal_distances(c.reference, c.goals) < 0.1)   # 200 samples: ~0.1 apart


def test_a_passing_frame_and_a_dwell_are_what_they_say():
    spec = PathSpec(n_frames=2, pass_offset=(0.0, 0.6), dwell=(20, 20))
    rng = np.random.default_rng(0)
    fam = PathFamily("x", "", spec)
    start, frames = fam.generator().configuration(rng)
    demo = trajectory(spec, start, frames, rng)
    goal = goal_points(spec, frames)[0]
    assert np.linalg.norm(goal - frames[0].origin) == pytest.approx(0.6)
    # the standstill: 20 samples within the noise of the goal point
    near = np.linalg.norm(demo - goal, axis=1) < 0.05
    assert near.sum() >= 20


def test_recorded_family_without_its_data_says_where_to_put_it(tmp_path):
    import dataclasses

    fam = dataclasses.replace(family("reach-target"), data_dir=str(tmp_path))
    assert not fam.available()
    with pytest.raises(SkillFileError, match="TPGP_DATA_DIR"):
        fam.problems("test")
    with pytest.raises(SkillError, match="unknown task family"):
        family("five-frame")


def test_presets_are_tpgp_options_and_overrides_are_typed(tmp_path):
    from skills import TPGP

    assert {"default", "paper"} <= set(preset_names())
    assert load_preset("default") == {}
    paper = load_preset("paper")
    assert paper["augment_copies"] == 0 and paper["risk_variance_floor"] == 0.0
    TPGP(**paper)
    assert apply_overrides({}, ["beta=1.5", "transit_bridge=true", "relevance_delay=auto"]) == \
        {"beta": 1.5, "transit_bridge": True, "relevance_delay": "auto"}
    with pytest.raises(SkillError, match="pass key=value"):
        apply_overrides({}, ["beta"])
    with pytest.raises(SkillFileError, match="unknown TPGP option"):
        apply_overrides({}, ["speed=2"])
    bad = tmp_path / "bad.yaml"
    bad.write_text("beta: [1, 2\n")
    with pytest.raises(SkillFileError, match="not valid YAML"):
        load_preset(str(bad))
    bad.write_text("- beta\n")
    with pytest.raises(SkillFileError, match="mapping"):
        load_preset(str(bad))
    with pytest.raises(SkillFileError, match="no TPGP preset"):
        load_preset("nonesuch")


def test_suite_scores_every_method_and_reports_the_ratio_to_the_better_tpgmm():
    res = run_suite(["pass-by"], ["tpgp", "tpgmm-viterbi", "tpgmm-forward", "transport-warp"], TINY, quick=True,
                    progress=False)
    f = res["families"]["pass-by"]
    assert set(f["methods"]) == {"tpgp", "tpgmm-viterbi", "tpgmm-forward", "transport-warp"}
    for v in f["methods"].values():
        assert v["frechet"] > 0 and 0.0 <= v["goal_rate"] <= 1.0 and v["cases"] == 4
    best = min(("tpgmm-viterbi", "tpgmm-forward"), key=lambda m: f["methods"][m]["frechet"])
    assert f["best_tpgmm"] == best
    assert f["ratio_to_best_tpgmm"] == pytest.approx(f["methods"]["tpgp"]["frechet"] / f["methods"][best]["frechet"])
    assert 0.0 <= f["p_value"] <= 1.0
    assert "| pass-by |" in markdown_table(res)


@pytest.mark.slow
def test_suite_command_writes_the_table_json_and_plot(tmp_path, capsys):
    out = tmp_path / "suite"
    sets = [a for k, v in TINY.items() for a in ("--set", f"{k}={v}")]
    assert main(["suite", "--quick", "--families", "dwell", "--methods", "tpgp,transport-blend", "--jobs", "2",
                 "--out", str(out), "--quiet", *sets]) == 0
    res = json.loads((out / "suite.json").read_text())
    assert set(res["families"]["dwell"]["methods"]) == {"tpgp", "transport-blend"}
    assert res["tpgp_options"] == TINY
    assert (out / "suite.png").stat().st_size > 0 and "| dwell |" in (out / "suite.md").read_text()
    assert "wrote" in capsys.readouterr().out


def test_suite_command_refuses_bad_input(capsys):
    assert main(["suite", "--families", "nonesuch", "--quiet"]) == 2
    assert "unknown task family 'nonesuch'" in capsys.readouterr().err
    assert main(["suite", "--set", "beta=-1", "--quiet"]) == 2
    assert "beta = -1" in capsys.readouterr().err
    assert main(["suite", "--jobs", "0", "--quiet"]) == 2
    assert "jobs = 0" in capsys.readouterr().err
