import json

import numpy as np
import pytest

from skills import Frame, RolloutResult
from skills.benchmark import Case, Scores, markdown_table, plot_cases, results_json, run_method, score_rollouts
from skills.errors import SkillError
from tpgp.cli import main


def line_case(offset=0.0):
    ref = np.stack([np.linspace(0, 4, 41), np.zeros(41)], 1)
    frames = [Frame.from_angle([2.0, 1.0 + offset], 0.0), Frame.from_angle([4.0, 0.0], 0.5)]
    return Case(ref[0], frames, ref, np.stack([f.origin for f in frames]))


def result(pos):
    T = len(pos)
    return RolloutResult(pos, np.linspace(0, 1, T), np.full((T, 2), 0.5), np.zeros_like(pos))


def test_score_rollouts_known_values():
    case = line_case()
    exact = score_rollouts([result(case.reference)], [case])
    np.testing.assert_allclose(exact.goal_distance, [[1.0, 0.0]])
    assert exact.frechet[0] == 0.0 and exact.fde[0] == 0.0
    shifted = score_rollouts([result(case.reference + [0.0, 0.5])], [case])
    assert shifted.frechet[0] == pytest.approx(0.5)
    assert shifted.fde[0] == pytest.approx(0.5)
    np.testing.assert_allclose(shifted.goal_distance, [[0.5, 0.5]])
    with pytest.raises(SkillError, match="one rollout per case"):
        score_rollouts([], [case])


def scores(frechet, seed=0):
    rng = np.random.default_rng(seed)
    n = len(frechet)
    return Scores(rng.uniform(0, 1, (n, 2)), np.asarray(frechet, float), rng.uniform(0, 1, n))


def test_table_marks_only_significantly_lower_rows_and_json_layout():
    rng = np.random.default_rng(1)
    sc = {"tpgmm-viterbi": {"train": scores(rng.uniform(2, 3, 20), 1), "test": scores(rng.uniform(2, 3, 20), 2)},
          "tpgp": {"train": scores(rng.uniform(0, 1, 20), 3), "test": scores(rng.uniform(2, 3, 20), 4)}}
    table = markdown_table(sc, ["tpgmm-viterbi", "tpgp"], title="T")
    rows = {line.split("|")[1].strip(): line.split("|")[2:-1] for line in table.splitlines() if line.startswith("| T")}
    # columns: goal1 train/test, goal2 train/test, Frechet train/test, FDE train/test
    assert rows["TPGP (var. min.)"][4].strip().startswith("**")
    assert not rows["TPGMM (Viterbi)"][4].strip().startswith("**")
    assert not rows["TPGP (var. min.)"][5].strip().startswith("**")  # same distribution on test
    out = json.loads(json.dumps(results_json(sc)))
    m = out["methods"]["tpgp"]
    assert len(m["goal_distance"]["train"]) == 2 and isinstance(m["frechet"]["test"], float)
    assert m["fde"]["train"] == pytest.approx(sc["tpgp"]["train"].fde.mean())
    p = out["p_values"]["tpgmm-viterbi"]
    assert p["frechet"]["train"] < 0.001 and p["frechet"]["test"] > 0.01
    assert len(p["goal_distance"]["test"]) == 2 and "fde" in p
    assert "tpgp" not in out["p_values"]


def test_run_method_batches_and_plots(tmp_path):
    from skills.tpgmm import TPGMM

    cases = [line_case(0.0), line_case(0.3)]
    from skills import Demonstration

    demos = [Demonstration(c.reference + [0.0, 0.01 * i], c.frames) for i, c in enumerate(cases)]
    skill = TPGMM(n_states=3, n_iter=5).fit(demos)
    s = run_method(skill, cases, progress=False, chunk=1)
    assert s.frechet.shape == (2,) and len(s.rollouts) == 2
    path = plot_cases(str(tmp_path / "p" / "fig.png"), cases, {"tpgmm-viterbi": s.rollouts, "tpgp": s.rollouts},
                      "t", "demo")
    assert (tmp_path / "p" / "fig.png").stat().st_size > 1000 and path.endswith("fig.png")


def test_bench2d_command_with_the_baseline(tmp_path, capsys):
    js = tmp_path / "r.json"
    rc = main(["bench2d", "--task", "two-frame", "--demos", "3", "--relevance-demos", "1", "--test", "3",
               "--methods", "tpgmm-viterbi,tpgmm-forward", "--tpgmm-states", "4", "--json", str(js),
               "--plots", str(tmp_path / "plots"), "--quiet"])
    assert rc == 0
    out = capsys.readouterr().out
    assert "Table II" in out and "| TPGMM (Viterbi) |" in out
    res = json.loads(js.read_text())
    for name in ("tpgmm-viterbi", "tpgmm-forward"):
        m = res["methods"][name]
        assert len(m["goal_distance"]["train"]) == 2 and len(m["goal_distance"]["test"]) == 2
        assert len(m["raw"]["train"]["frechet"]) == 4 and len(m["raw"]["test"]["frechet"]) == 3
        assert res["tpgmm_settings"][name]["n_states"] == 4
    assert (tmp_path / "plots" / "two-frame_fig6_test.png").exists()


def test_bench2d_rejects_bad_arguments(capsys):
    assert main(["bench2d", "--task", "two-frame", "--methods", "gmr"]) == 2
    assert "unknown method" in capsys.readouterr().err
    assert main(["bench2d", "--task", "two-frame", "--test", "1"]) == 2
    assert "--test" in capsys.readouterr().err
    assert main(["bench2d", "--task", "two-frame", "--tune-tpgmm", "--validation", "0"]) == 2
    assert "--validation 0" in capsys.readouterr().err
    # a bad TPGMM setting is refused, not replaced by the tuned default (0 once was)
    for flag, value in (("--tpgmm-states", "0"), ("--tpgmm-reg", "-1"), ("--tpgmm-control-cost", "0")):
        assert main(["bench2d", "--task", "two-frame", "--methods", "tpgmm-viterbi", flag, value]) == 2
        assert f"{flag} {value}" in capsys.readouterr().err
    # TPGP's settings come from --config / --set, checked by TPGP before any work
    assert main(["bench2d", "--task", "two-frame", "--set", "end_rest=-1"]) == 2
    assert "end_rest = -1" in capsys.readouterr().err
    assert main(["bench2d", "--task", "two-frame", "--set", "no_such_option=1"]) == 2
    assert "unknown TPGP option(s) ['no_such_option']" in capsys.readouterr().err
    assert main(["bench2d", "--task", "two-frame", "--set", "beta"]) == 2
    assert "pass key=value" in capsys.readouterr().err
    assert main(["bench2d", "--task", "two-frame", "--config", "nonesuch"]) == 2
    assert "no TPGP preset 'nonesuch'" in capsys.readouterr().err


@pytest.mark.slow
def test_bench2d_command_with_tpgp(tmp_path, capsys):
    js = tmp_path / "r.json"
    rc = main(["bench2d", "--task", "two-frame", "--demos", "3", "--relevance-demos", "2", "--test", "2",
               "--methods", "tpgp,tpgp-no-varmin,tpgmm-viterbi", "--tpgp-inducing", "32", "--json", str(js), "--quiet"])
    assert rc == 0
    res = json.loads(js.read_text())
    assert set(res["methods"]) == {"tpgp", "tpgp-no-varmin", "tpgmm-viterbi"}
    # the ablation is the trained skill with the term off, not a second fit
    assert res["timings_s"]["tpgp-no-varmin"]["fit_shared_with"] == "tpgp"
    assert "fit_shared_with" not in res["timings_s"]["tpgp"]
    # TPGP's own defaults: no command carries TPGP settings of its own
    assert res["tpgp_options"] == {"n_inducing": 32}
    assert "tpgmm-viterbi" in res["p_values"] and "frechet_ratio_test" in res
    out = capsys.readouterr().out
    assert "TPGP / tpgmm-viterbi test Frechet" in out and "TPGP with 32 inducing points" in out


def test_bench2d_rejects_bad_relevance_folds(capsys):
    assert main(["bench2d", "--task", "two-frame", "--relevance-folds", "1"]) == 2
    assert "--relevance-folds must be 0" in capsys.readouterr().err
    assert main(["bench2d", "--task", "two-frame", "--demos", "1", "--relevance-demos", "1",
                 "--relevance-folds", "2"]) == 2
    assert "fewer than 2 of the 2 demos" in capsys.readouterr().err


def test_bench2d_rejects_bad_tpgp_inducing(capsys):
    assert main(["bench2d", "--task", "two-frame", "--tpgp-inducing", "1"]) == 2
    assert "--tpgp-inducing must be at least 2" in capsys.readouterr().err
