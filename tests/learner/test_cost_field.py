"""The numpy cost field the web process draws (server/cost_field.py) is the learner's cost at a
point: the same saturating terms and the same tower penalties, against ``learner.Cost``."""

import numpy as np

from learner import Cost, block_widths
from server.cost_field import cost_at, penalties


def test_cost_field_is_the_learners_cost_at_points():
    rng = np.random.default_rng(0)
    edge, target = 0.04, np.array([0.02, -0.05, 1.1])
    centres = [target + [0, 0.04, 0], target + [0, 0.08, 0]]
    cost = Cost(target, block_widths(edge), penalties(centres, edge))
    points = target + rng.normal(0, 0.05, (200, 3))
    np.testing.assert_allclose(
        cost_at(points, target, edge, centres), cost(points), rtol=1e-12, atol=1e-12
    )
    assert cost_at(target, target, edge) == 0.0  # at the target, no obstacles: no cost
