"""The batch-dependence probe's arithmetic (the runs themselves are a measurement)."""

import numpy as np
import pytest

from benchmarks.batch_dependence import divergence, parse_seeds


def test_seed_lists_and_ranges():
    assert parse_seeds("1064-1067") == [1064, 1065, 1066, 1067]
    assert parse_seeds("1041,1090,1085") == [1041, 1090, 1085]
    assert parse_seeds("7,10-11") == [7, 10, 11]
    with pytest.raises(ValueError, match="empty"):
        parse_seeds("9-8")


def test_divergence_finds_the_first_differing_step_over_the_common_steps():
    base = np.zeros((6, 2))
    u = base.copy()
    assert divergence(u, base, (3, 6)) == {"first_step": None, "max_by": {3: 0.0, 6: 0.0}}
    u[2, 1] = 1e-7
    u[4, 0] = -0.5
    got = divergence(u[:5], base, (2, 3, 5, 6))  # a crashed run: 5 steps against 6
    assert got["first_step"] == 2
    assert got["max_by"] == {2: 0.0, 3: pytest.approx(1e-7), 5: 0.5}
