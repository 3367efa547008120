"""The batched clearance (``batched.clearance``) against the host's ``envs.clearance``.

The host's hand-built cases (``tests/envs/test_clearance.py`` works them out) with masked
rows added, then the real highway-env scenes of ``conftest.scenes`` in float64, where the
two must agree to rounding, and a jit + vmap over a batch, equal to one by one.
"""

from __future__ import annotations

import numpy as np
import pytest

jax = pytest.importorskip("jax")

import jax.numpy as jnp  # noqa: E402

from mpcbuilder.driving.batched import Perceived, body_clearance  # noqa: E402
from mpcbuilder.driving.envs import clearance as host  # noqa: E402
from mpcbuilder.driving.scene import Observation  # noqa: E402

LANES = (0.0, 4.0, 8.0)
CASES = [  # (ego, rows): the host test's scenes
    ((0.0, 4.0, 0.0, 25.0), [(12.0, 4.0, 20.0, 0.0)]),
    ((0.0, 4.0, 0.0, 25.0), [(3.0, 7.5, 25.0, 0.0), (30.0, 4.0, 15.0, 0.0)]),
    ((0.0, 4.0, 0.0, 25.0), [(2.0, 4.5, 25.0, 0.0)]),
    ((0.0, 4.0, 0.0, 25.0), [(-10.0, 4.0, 30.0, 0.0), (10.0, 7.0, 20.0, 0.0)]),
    ((0.0, 4.0, 0.6435, 25.0), [(0.0, 9.0, 0.0, 0.0), (0.0, 9.0, 20.0, 15.0)]),
]


def test_hand_cases_equal_the_host_and_masked_rows_count_for_nothing():
    with jax.enable_x64(True):
        for ego, rows in CASES:
            expected = host.body_clearance(Observation(0.0, ego, rows, LANES))
            # a masked row sitting on the ego would be a contact if it counted
            padded = np.array([*rows, (0.5, 4.0, 0.0, 0.0)])
            valid = np.array([True] * len(rows) + [False])
            p = Perceived(ego=jnp.asarray(ego), vehicles=jnp.asarray(padded),
                          valid=jnp.asarray(valid), lane_centers=jnp.asarray(LANES))  # fmt: skip
            np.testing.assert_allclose(np.asarray(body_clearance(p)), expected, rtol=1e-12)
        none = Perceived(ego=jnp.asarray(CASES[0][0]), vehicles=jnp.zeros((2, 4)),
                         valid=jnp.zeros(2, bool), lane_centers=jnp.asarray(LANES))  # fmt: skip
        assert np.asarray(body_clearance(none)).tolist() == [np.inf, np.inf]


def test_real_scenes_agree_with_the_host_and_a_batch_with_one_by_one(scenes):
    clearance = jax.jit(body_clearance)
    finite_ttc = 0
    with jax.enable_x64(True):
        for n, (obs, p) in enumerate(scenes):
            expected = host.body_clearance(obs)
            got = np.asarray(clearance(p))
            np.testing.assert_allclose(got, expected, rtol=1e-12, err_msg=f"scene {n}")
            finite_ttc += bool(np.isfinite(expected.ttc))
        batch = jax.tree.map(lambda *xs: jnp.stack(xs), *[p for _, p in scenes[:4]])
        together = np.asarray(jax.jit(jax.vmap(body_clearance))(batch))
        one_by_one = np.stack([np.asarray(clearance(p)) for _, p in scenes[:4]])
        np.testing.assert_array_equal(together, one_by_one)
    assert finite_ttc > 0  # the scenes hold a car closing in the ego's path
