"""benchmarks/demo_floor.py, skills.benchmark.transport_blend and transport_warp: bench2d's floor and references."""

import json

import numpy as np
import pytest

from conftest import load_benchmark
from skills import tasks
from skills.benchmark import frame_keypoints, smoothstep, transport_blend, transport_warp
from skills.errors import SkillError
from skills.frames import Frame


def test_transport_blend_moves_each_copy_rigidly_and_blends_between_knots():
    x = np.stack([np.linspace(0.0, 4.0, 41), np.zeros(41)], 1)
    phase = np.linspace(0.0, 1.0, 41)
    a, b = Frame.from_angle([0.0, 0.0], 0.0), Frame.from_angle([4.0, 0.0], 0.0)
    a2, b2 = Frame.from_angle([1.0, 1.0], np.pi / 2), Frame.from_angle([1.0, 5.0], np.pi / 2)
    # both frames moved by the same rigid motion: the blend is the moved curve, whatever the weights
    y = transport_blend(x, phase, [0.2, 0.8], [a, b], [a2, b2])
    np.testing.assert_allclose(y, np.stack([1.0 - x[:, 1], 1.0 + x[:, 0]], 1), atol=1e-12)
    # the second frame moved on its own: copy 0 up to the first knot, copy 1 after the last,
    # the smoothstep weight in between
    b3 = Frame.from_angle([4.0, 2.0], 0.0)
    y = transport_blend(x, phase, [0.2, 0.8], [a, b], [a, b3])
    w = np.where(phase <= 0.2, 0.0, np.where(phase >= 0.8, 1.0, smoothstep((phase - 0.2) / 0.6)))
    np.testing.assert_allclose(y[:, 1], 2.0 * w, atol=1e-12)
    np.testing.assert_allclose(y[:, 0], x[:, 0], atol=1e-12)


def test_transport_blend_hands_over_frame_by_frame_between_interior_knots():
    # three frames, the middle and last moved up by 1 and 3: the lateral offset follows
    # 0 -> 1 between the first two knots, 1 -> 3 between the last two
    x = np.stack([np.linspace(0.0, 6.0, 61), np.zeros(61)], 1)
    phase = np.linspace(0.0, 1.0, 61)
    frames = [Frame.from_angle([0.0, 0.0], 0.0), Frame.from_angle([3.0, 0.0], 0.0), Frame.from_angle([6.0, 0.0], 0.0)]
    moved = [frames[0], Frame.from_angle([3.0, 1.0], 0.0), Frame.from_angle([6.0, 3.0], 0.0)]
    y = transport_blend(x, phase, [0.1, 0.5, 0.9], frames, moved)
    s1, s2 = np.clip((phase - 0.1) / 0.4, 0, 1), np.clip((phase - 0.5) / 0.4, 0, 1)
    expect = np.where(phase <= 0.5, smoothstep(s1), 1.0 + 2.0 * smoothstep(s2))
    np.testing.assert_allclose(y[:, 1], expect, atol=1e-12)


def test_transport_blend_rejects_mismatched_knots():
    x, phase = np.zeros((5, 2)), np.linspace(0.0, 1.0, 5)
    f = Frame.from_angle([0.0, 0.0], 0.0)
    with pytest.raises(SkillError, match="knots"):
        transport_blend(x, phase, [0.0, 0.5, 1.0], [f, f], [f, f])
    with pytest.raises(SkillError, match="increasing"):
        transport_blend(x, phase, [0.5, 0.5], [f, f], [f, f])
    with pytest.raises(SkillError, match="finite"):
        transport_blend(x, phase, [0.0, np.nan], [f, f], [f, f])
    with pytest.raises(SkillError, match=r"\(T, d\)"):
        transport_blend(np.zeros((5, 3)), phase, [0.0, 1.0], [f, f], [f, f])


def test_frame_keypoints_are_the_origins_and_axis_tips():
    f = Frame.from_angle([1.0, 2.0], np.pi / 2)
    k = frame_keypoints([f, Frame.from_angle([0.0, 0.0], 0.0)], scale=0.5)
    assert k.shape == (10, 2)
    np.testing.assert_allclose(k[:5], [[1.0, 2.0], [1.0, 2.5], [1.0, 1.5], [0.5, 2.0], [1.5, 2.0]], atol=1e-12)
    with pytest.raises(SkillError, match="positive length"):
        frame_keypoints([f], scale=0.0)


def test_transport_warp_moves_rigidly_with_the_keypoints_and_through_them():
    a, b = Frame.from_angle([0.0, 0.0], 0.0), Frame.from_angle([4.0, 0.0], 0.3)
    x = np.stack([np.linspace(-1.0, 5.0, 61), np.sin(np.linspace(0.0, 3.0, 61))], 1)
    pose = Frame.from_angle([2.0, -1.0], 1.2)
    moved = [Frame(pose.to_global(f.origin[None])[0], pose.rotation @ f.rotation) for f in (a, b)]
    # one rigid motion of every keypoint: the map is that motion (a thin-plate spline keeps affine maps)
    np.testing.assert_allclose(transport_warp(x, frame_keypoints([a, b]), frame_keypoints(moved)), pose.to_global(x),
                               atol=1e-9)
    # the second frame moved on its own: the first frame's keypoints stay, the second's go where it went,
    # and the map is smooth in between (no jump from one sample to the next beyond the curve's own)
    b2 = Frame.from_angle([4.0, 2.0], -0.5)
    src, dst = frame_keypoints([a, b]), frame_keypoints([a, b2])
    np.testing.assert_allclose(transport_warp(src, src, dst), dst, atol=1e-9)
    y = transport_warp(x, src, dst)
    assert np.max(np.linalg.norm(np.diff(y, axis=0), axis=1)) < 3.0 * np.max(np.linalg.norm(np.diff(x, axis=0), axis=1))


def test_transport_warp_rejects_bad_keypoints():
    f, g = Frame.from_angle([0.0, 0.0], 0.0), Frame.from_angle([3.0, 0.0], 0.0)
    k = frame_keypoints([f, g])
    x = np.zeros((5, 2))
    with pytest.raises(SkillError, match="same points"):
        transport_warp(x, k, k[:-1])
    with pytest.raises(SkillError, match=r"\(T, d\)"):
        transport_warp(np.zeros((5, 3)), k, k)
    with pytest.raises(SkillError, match="NaN"):
        transport_warp(np.full((5, 2), np.nan), k, k)
    with pytest.raises(SkillError, match="coincide"):
        transport_warp(x, frame_keypoints([f, f]), k)
    # an axis tip on the other frame's origin: the spline's system is singular, refused rather than solved
    with pytest.raises(SkillError, match="coincide"):
        transport_warp(x, frame_keypoints([f, g], scale=3.0), frame_keypoints([f, g], scale=3.0))


@pytest.mark.parametrize("carry, task", [("transported_demos", "two-frame"), ("warped_demos", "three-frame")])
def test_demos_carried_into_their_own_configurations_are_the_aligned_demos(carry, task):
    floor = load_benchmark("demo_floor")
    demos = tasks.generate(task, 4, seed=3)
    configs = [tasks.configuration_of(d) for d in demos[:2]]
    copies = getattr(floor, carry)(demos, configs, samples=150)
    assert copies.shape == (2, 4, 150, 2)
    from skills.alignment import align_keypoints

    aligned = align_keypoints(demos).demos
    u = np.linspace(0.0, 1.0, 150)
    for c in range(2):
        d = aligned[c]
        own = np.stack([np.interp(u, d.phase, d.positions[:, j]) for j in range(2)], 1)
        np.testing.assert_allclose(copies[c, c], own, atol=1e-8)
        # another demo carried into this configuration starts at its start and ends at its last frame
        np.testing.assert_allclose(copies[c, 3, 0], configs[c].start, atol=1e-8)
        assert np.linalg.norm(copies[c, 3, -1] - configs[c].frames[-1].origin) < 0.1


def test_demo_floor_sets_a_bench2d_result_beside_its_floor_and_refuses_another_test_set(tmp_path, capsys):
    floor = load_benchmark("demo_floor")
    bench = {"task": "two-frame", "seed": 0, "n_test": 3, "n_policy_demos": 3, "n_relevance_demos": 2,
             "methods": {"tpgp": {"frechet": {"test": 0.5}}, "tpgmm-viterbi": {"frechet": {"test": 0.8}}}}
    path = tmp_path / "b.json"
    path.write_text(json.dumps(bench))
    assert floor.main(["--test", "3", "--demos", "5", "--bench2d", f"two-frame={path}"]) == 0
    out = json.loads(capsys.readouterr().out)
    entry = out["tasks"]["two-frame"]
    oracle = entry["references"]["oracle-best-demo"]["mean"]
    assert entry["target_tpgp_frechet"]["value"] == pytest.approx(0.48)
    assert entry["tpgp_over_oracle_best_demo"] == pytest.approx(0.5 / oracle)
    warp = entry["references"]["oracle-best-warp"]["mean"]
    assert entry["tpgp_over_oracle_best_warp"] == pytest.approx(0.5 / warp)
    assert entry["target_tpgp_frechet"]["over_oracle_best_warp"] == pytest.approx(0.48 / warp)
    assert out["n_demos"] == 5 and "target_tpgp_frechet" not in out["tasks"]["three-frame"]
    with pytest.raises(SystemExit):
        floor.main(["--test", "4", "--demos", "5", "--bench2d", f"two-frame={path}"])
    assert "run with test 3; pass --test 3" in capsys.readouterr().err


def test_demo_floor_rejects_bad_arguments(capsys):
    floor = load_benchmark("demo_floor")
    for argv, msg in ((["--demos", "1"], "at least 2"), (["--test", "0"], "at least 1"),
                      (["--bench2d", "four-frame=x.json"], "TASK=FILE")):
        with pytest.raises(SystemExit):
            floor.main(argv)
        assert msg in capsys.readouterr().err
