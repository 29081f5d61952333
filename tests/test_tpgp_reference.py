"""TPGP's rollouts against saved ones: a restructuring of the code must not change what it computes."""

import numpy as np
import pytest

from reference_rollouts import PATH, rollouts


@pytest.mark.slow
def test_rollouts_equal_the_saved_reference():
    ref = np.load(PATH, allow_pickle=False)
    new = rollouts()
    assert set(new) == set(ref.files)
    for key in ref.files:
        np.testing.assert_allclose(new[key], ref[key], rtol=0, atol=1e-9, err_msg=key)
