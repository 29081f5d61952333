"""A rollout from part-way (start_phase) is the rest of the rollout from the start."""
import numpy as np
import pytest

from conftest import TPGP_FAST
from skills import TPGP, SkillError


@pytest.fixture(scope="module")
def model(demos):
    return TPGP(seed=0, **TPGP_FAST).fit(demos[:6], demos[6:])


def test_rollout_from_part_way_continues_the_rollout(model, demos):
    frames = demos[0].frames
    full = model.rollout(demos[0].positions[0], frames)
    k = len(full) // 3
    rest = model.rollout(full.positions[k], frames, start_phase=full.phase[k])
    n = min(len(rest), len(full) - k)
    assert n > 10
    assert np.allclose(rest.positions[:n], full.positions[k:k + n], atol=1e-12)
    assert rest.phase[0] == pytest.approx(full.phase[k]) and rest.reached_end


def test_batched_start_phases(model, demos):
    starts = np.stack([d.positions[0] for d in demos[:2]])
    outs = model.rollout(starts, [d.frames for d in demos[:2]], start_phase=[0.0, 0.5])
    assert outs[0].phase[0] == 0.0 and outs[1].phase[0] == pytest.approx(0.5)


@pytest.mark.parametrize("bad", [-0.1, 1.0, float("nan"), [0.1, 0.2, 0.3]])
def test_bad_start_phase_is_refused(model, demos, bad):
    with pytest.raises(SkillError, match="start_phase"):
        model.rollout(demos[0].positions[0], demos[0].frames, start_phase=bad)
