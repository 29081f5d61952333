import json

import numpy as np
import pytest

from skills.errors import SkillFileError
from tpgp.cli import main
from tpgp.commands.bench_pbdlib import load_reach_target, protocol_splits

from conftest import SHARED

DATA = SHARED / "data" / "pbdlib" / "reach_target.npz"
needs_data = pytest.mark.skipif(not DATA.exists(), reason=f"pbdlib reach_target data not found at {DATA} "
                                "(../shared beside the checkout holds it in CI)")


@needs_data
def test_load_reach_target():
    demos = load_reach_target(DATA)
    assert len(demos) == 9
    for d in demos:
        assert d.dim == 2 and d.n_frames == 2 and 72 <= d.n_samples <= 92
        # frame 0 at the start, frame 1 at the target (README)
        assert np.linalg.norm(d.positions[0] - d.frames[0].origin) < 3.0
        assert np.linalg.norm(d.positions[-1] - d.frames[1].origin) < 7.0


def test_load_errors(tmp_path):
    with pytest.raises(SkillFileError, match="does not exist"):
        load_reach_target(tmp_path / "missing.npz")
    np.savez(tmp_path / "other.npz", y=np.zeros(3))
    with pytest.raises(SkillFileError, match="x_0"):
        load_reach_target(tmp_path / "other.npz")
    np.savez(tmp_path / "partial.npz", x_0=np.zeros((20, 2)))
    with pytest.raises(SkillFileError, match="A_0"):
        load_reach_target(tmp_path / "partial.npz")


def test_protocol_splits():
    splits = protocol_splits(9, 30, seed=4)
    assert splits == protocol_splits(9, 30, seed=4)
    assert splits != protocol_splits(9, 30, seed=5)
    sizes = set()
    for train, test in splits:
        assert not set(train) & set(test) and sorted(train + test) == list(range(9))
        sizes.add(len(train))
    assert sizes == {5, 6, 7}


@needs_data
def test_bench_pbdlib_command_with_the_baseline(tmp_path, capsys):
    js = tmp_path / "r.json"
    rc = main(["bench-pbdlib", "--data", str(DATA), "--repeats", "2", "--methods", "tpgmm-viterbi,tpgmm-forward",
               "--tpgmm-states", "4", "--json", str(js), "--plots", str(tmp_path), "--quiet"])
    assert rc == 0
    out = capsys.readouterr().out
    assert "| TPGMM (Viterbi) |" in out
    res = json.loads(js.read_text())
    n_cases = sum(len(test) for _, test in res["splits"])
    for name in ("tpgmm-viterbi", "tpgmm-forward"):
        m = res["methods"][name]
        assert len(m["raw"]["test"]["frechet"]) == n_cases
        assert np.isfinite(m["median"]["test"]["frechet"]) and np.isfinite(m["median"]["test"]["fde"])
        for key in ("frechet", "fde"):
            lo, hi = m["median_ci95"]["test"][key]
            assert lo <= m["median"]["test"][key] <= hi
    assert "95 % CI" in out
    assert (tmp_path / "reach_target_heldout.png").exists()


def test_bench_pbdlib_reports_missing_data(tmp_path, capsys):
    assert main(["bench-pbdlib", "--data", str(tmp_path / "none.npz"), "--methods", "tpgmm-viterbi"]) == 2
    assert "does not exist" in capsys.readouterr().err


@needs_data
@pytest.mark.slow
def test_bench_pbdlib_command_with_tpgp(tmp_path):
    js = tmp_path / "r.json"
    assert main(["bench-pbdlib", "--data", str(DATA), "--repeats", "1", "--methods", "tpgp,tpgmm-viterbi",
                 "--json", str(js), "--quiet"]) == 0
    res = json.loads(js.read_text())
    assert "tpgmm-viterbi" in res["p_values"]
    assert np.isfinite(res["methods"]["tpgp"]["median"]["test"]["frechet"])
    assert "median_ci95" not in res["methods"]["tpgp"]   # one split: no interval
    diff = res["paired_differences"]["tpgmm-viterbi"]["test"]["frechet"]
    tpgp, other = (np.array(res["methods"][m]["raw"]["test"]["frechet"]) for m in ("tpgp", "tpgmm-viterbi"))
    assert diff["median"] == pytest.approx(np.median(tpgp - other)) and "ci95" not in diff
    assert res["tpgp_options"] == {}   # TPGP's defaults
    # two splits in two spawned workers: the first split is the same split (same seed), and TPGP,
    # seeded per split, gives it the same reproductions as in this process
    js2 = tmp_path / "r2.json"
    assert main(["bench-pbdlib", "--data", str(DATA), "--repeats", "2", "--methods", "tpgp", "--jobs", "2",
                 "--json", str(js2), "--quiet"]) == 0
    res2 = json.loads(js2.read_text())
    first = [k for k, (split, _) in enumerate(res2["cases"]) if split == 0]
    assert [res2["cases"][k] for k in first] == res["cases"]
    np.testing.assert_allclose([res2["methods"]["tpgp"]["raw"]["test"]["frechet"][k] for k in first],
                               res["methods"]["tpgp"]["raw"]["test"]["frechet"], rtol=1e-9)


def test_bench_pbdlib_takes_tpgp_settings_as_data(tmp_path, capsys):
    none = str(tmp_path / "none.npz")
    assert main(["bench-pbdlib", "--data", none, "--set", "fusion=sum"]) == 2
    assert "fusion = 'sum'" in capsys.readouterr().err


def test_bench_pbdlib_rejects_bad_relevance_splits(tmp_path, capsys):
    # checked before the data is read: the path need not exist
    none = str(tmp_path / "none.npz")
    assert main(["bench-pbdlib", "--data", none, "--relevance-folds", "6"]) == 2
    assert "--relevance-folds must be between 2 and 5" in capsys.readouterr().err
    assert main(["bench-pbdlib", "--data", none, "--relevance-folds", "1"]) == 2
    assert main(["bench-pbdlib", "--data", none, "--relevance-demos", "4"]) == 2
    assert "--relevance-demos must be between 0" in capsys.readouterr().err
    # a bad TPGMM setting is refused, not replaced by the tuned default
    assert main(["bench-pbdlib", "--data", none, "--methods", "tpgmm-viterbi", "--tpgmm-states", "0"]) == 2
    assert "--tpgmm-states 0: n_states = 0" in capsys.readouterr().err


@needs_data
def test_jobs_run_the_splits_in_processes_with_the_same_results(tmp_path, capsys):
    runs = {}
    for jobs in (1, 2):
        js = tmp_path / f"r{jobs}.json"
        assert main(["bench-pbdlib", "--data", str(DATA), "--repeats", "3", "--methods", "tpgmm-viterbi",
                     "--tpgmm-states", "4", "--jobs", str(jobs), "--json", str(js), "--quiet"]) == 0
        runs[jobs] = json.loads(js.read_text())
    assert runs[2]["jobs"] == 2
    np.testing.assert_allclose(runs[2]["methods"]["tpgmm-viterbi"]["raw"]["test"]["frechet"],
                               runs[1]["methods"]["tpgmm-viterbi"]["raw"]["test"]["frechet"], rtol=1e-9)
    capsys.readouterr()
    assert main(["bench-pbdlib", "--data", str(DATA), "--jobs", "0"]) == 2
    assert "--jobs is 0; pass at least 1" in capsys.readouterr().err


@needs_data
@pytest.mark.slow
def test_tpgp_fits_the_split_whose_float32_training_was_not_psd():
    """Seed 2's tenth split with `end_rest=20`: one cross-fitted fold's float32 training ended in
    gpytorch's NotPSDError (two inducing points of the phase output 0.006 lengthscales apart) and
    stopped the command. The training is now redone in float64 and the skill rolls out. Whether the
    float32 training fails depends on the platform's floating point (it did here with one torch
    thread), so the test asks only that the fit completes; the fallback itself is tested in
    test_policy.py."""
    import warnings

    import torch

    torch.set_num_threads(1)

    from skills import TPGP
    from tpgp.commands import bench_pbdlib as B

    demos = load_reach_target(DATA)
    train_idx, test_idx = protocol_splits(len(demos), 20, seed=2)[9]
    assert train_idx == [0, 1, 3, 6, 7]
    options = {"fusion": "position", "local_starts": "frames", "augment_horizon": 10, "risk_variance_floor": 0.0,
               "relevance_outlier_weight": 0.2, "end_rest": 20}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")   # the float64 fallback's warning, where float32 fails
        skill = TPGP(seed=2, relevance_folds=B.RELEVANCE_FOLDS, **options).fit([demos[i] for i in train_idx])
    for i in test_idx:
        r = skill.rollout(demos[i].positions[0], demos[i].frames)
        assert np.all(np.isfinite(r.positions))
