import numpy as np
import pytest

from skills import Demonstration, DemonstrationError, Frame, align_keypoints


def _warped_demos(n=5, seed=0):
    """Polylines start -> o1 -> o2_i -> end that, in each frame's coordinates,
    meet each other only at that frame's origin (rays through the origin at
    distinct angles), each re-timed by a known warp u -> g(u) = u + a sin(pi u)
    sin(2 pi u) (monotone for |a| < 0.15). Returns the demos and the progress
    (N, 2) at which each demo passes o1 and o2."""
    rng = np.random.default_rng(seed)
    demos, true_keys = [], []
    for i in range(n):
        gam = 0.2 + 1.2 * i / max(n - 1, 1)
        th, psi, kap = rng.uniform(-0.6, 0.6), rng.uniform(-0.25, 0.25), rng.uniform(-1.0, 1.0)
        o1, o2 = np.zeros(2), 6 * np.array([np.cos(gam), np.sin(gam)])
        frames = [Frame(o1, np.eye(2)), Frame.from_angle(o2, gam + kap)]
        way = np.array([-3 * np.array([np.cos(th), np.sin(th)]), o1, o2,
                        o2 + 3 * np.array([np.cos(gam + psi), np.sin(gam + psi)])])
        seg = np.linalg.norm(np.diff(way, axis=0), axis=1)
        s_way = np.concatenate([[0], np.cumsum(seg)]) / seg.sum()
        T = 200 + 5 * i
        u = np.linspace(0, 1, T)
        a = rng.uniform(-0.15, 0.15)
        g = u + a * np.sin(np.pi * u) * np.sin(2 * np.pi * u)
        pos = np.stack([np.interp(g, s_way, way[:, j]) for j in range(2)], axis=1)
        true_keys.append([np.interp(s_way[1], g, u), np.interp(s_way[2], g, u)])
        demos.append(Demonstration(pos, frames, {"clock": u[:, None]}))
    return demos, np.array(true_keys)


def test_recovers_known_warps():
    demos, true_keys = _warped_demos()
    al = align_keypoints(demos)
    # eq. (5) keypoints are where each demo passes the frames' origins
    np.testing.assert_allclose(al.keypoints, true_keys, atol=0.02)
    assert np.ptp(true_keys[:, 0]) > 0.05  # the warps really differ
    for demo, aligned in zip(demos, al.demos):
        assert aligned.n_samples == demo.n_samples
        for m in range(2):
            k = aligned.phase[np.argmin(np.linalg.norm(aligned.local_positions(m), axis=1))]
            assert abs(k - al.common[m]) < 0.02
        np.testing.assert_allclose(aligned.positions[[0, -1]], demo.positions[[0, -1]], atol=1e-12)
    assert al.unenforced == []


def test_extras_follow_the_warp():
    demos, _ = _warped_demos(3, seed=2)
    al = align_keypoints(demos)
    for demo, aligned, w in zip(demos, al.demos, al.warps):
        # the 'clock' extra is the original progress: after resampling it equals the inverse warp
        np.testing.assert_allclose(aligned.extras["clock"][:, 0], w.inverse(aligned.phase), atol=1e-9)
        assert np.all(np.diff(aligned.extras["clock"][:, 0]) > 0)


def test_held_out_demos_align_to_reference():
    demos, true_keys = _warped_demos(6, seed=1)
    ref = align_keypoints(demos[:4])
    held = align_keypoints(demos[4:], reference=demos[:4], common=ref.common)
    np.testing.assert_allclose(held.keypoints, true_keys[4:], atol=0.02)
    for aligned in held.demos:
        for m in range(2):
            k = aligned.phase[np.argmin(np.linalg.norm(aligned.local_positions(m), axis=1))]
            assert abs(k - ref.common[m]) < 0.02


def test_alignment_errors():
    demos, _ = _warped_demos(2)
    with pytest.raises(DemonstrationError, match="at least 2"):
        align_keypoints(demos[:1])
    with pytest.raises(DemonstrationError, match="one value per frame"):
        align_keypoints(demos, common=[0.5])


def _descend_and_lift(T, bottom, lean, seed):
    """A reach that goes down a vertical line onto a point `bottom` above the
    frame's origin and back up it (a grasp in the object's frame): demos share the
    whole line, so eq. (3)'s minimum is a near-tie along it. `lean` tilts the line
    by a hair so the plain argmin picks its top, far from the grasp."""
    rng = np.random.default_rng(seed)
    s = np.concatenate([np.linspace(0, 1, T // 2), np.linspace(1, 0, T - T // 2)])  # 0 top -> 1 bottom -> 0 top
    z = 1.0 - (1.0 - bottom) * s
    x = lean * s + rng.normal(0, 1e-5, T)
    return np.stack([x, z], axis=1), int(np.argmax(s))


def test_near_tie_along_a_shared_stretch_resolves_at_the_frame():
    from skills.alignment import closest_point_progress

    a, k_bottom = _descend_and_lift(101, 0.1, 0.0, 0)
    b, _ = _descend_and_lift(121, 0.1, 0.003, 1)  # b leans away at the bottom: closest to a at the top
    plain = closest_point_progress(a, b)
    assert abs(plain - k_bottom / 100) > 0.3  # the paper's argmin lands far from the grasp
    tied = closest_point_progress(a, b, tolerance=0.01)
    assert tied == pytest.approx(k_bottom / 100, abs=0.011)
    # a tolerance below the near-tie's width leaves the plain argmin
    assert closest_point_progress(a, b, tolerance=1e-7) == plain


def test_tolerance_keeps_the_known_warps_and_rejects_bad_values():
    demos, true_keys = _warped_demos()
    al = align_keypoints(demos, tolerance=0.02)
    np.testing.assert_allclose(al.keypoints, true_keys, atol=0.02)
    with pytest.raises(DemonstrationError, match="tolerance"):
        align_keypoints(demos, tolerance=-0.1)
    with pytest.raises(DemonstrationError, match="tolerance"):
        align_keypoints(demos, tolerance=float("nan"))
