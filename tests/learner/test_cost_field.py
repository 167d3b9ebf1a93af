"""The numpy cost field the web process draws (server/cost_field.py) is the learner's cost at a
point: the same saturating terms and the same tower penalties, against ``learner.Cost``."""

import numpy as np
import pytest

from learner import Cost, block_widths
from server.cost_field import CORE_LAYERS, CORE_POINTS, RIM_POINTS, cost_at, penalties

SIZES = {"centres": 2, "rim": 1 + RIM_POINTS, "solid": 1 + RIM_POINTS + 3 * (CORE_POINTS + 1)}


@pytest.mark.parametrize("shape", ["centres", "rim", "solid"])
def test_cost_field_is_the_learners_cost_at_points(shape):
    rng = np.random.default_rng(0)
    edge, target = 0.04, np.array([0.02, -0.05, 1.1])
    centres = [target + [0, 0.08, 0], target + [0, 0.04, 0]]  # the top block last; up is -y
    obstacles = penalties(centres, edge, shape, target)
    assert len(CORE_LAYERS) == 3 and len(obstacles) == SIZES[shape]
    cost = Cost(target, block_widths(edge), obstacles)
    points = target + rng.normal(0, 0.05, (200, 3))
    np.testing.assert_allclose(
        cost_at(points, target, edge, centres, shape), cost(points), rtol=1e-12, atol=1e-12
    )
    assert cost_at(target, target, edge) == 0.0  # at the target, no obstacles: no cost


def test_the_rim_lies_around_the_top_blocks_axis_below_the_target():
    edge, target = 0.04, np.array([0.02, -0.05, 1.1])
    top = target + [0, 0.04, 0]  # up is -y
    rim = [c for c, _, _ in penalties([top], edge, "rim", target)]
    rel = np.array(rim) - top
    np.testing.assert_allclose(-rel[:, 1], 0.75 * edge)  # 3/4 of an edge up
    np.testing.assert_allclose(np.hypot(rel[:, 0], rel[:, 2]), 1.2 * edge)
    with pytest.raises(ValueError, match="target"):
        penalties([top], edge, "rim")
    below = top + [0, 0.04, 0]  # the rim goes round the block the target rests on, first or last
    for centres in ([below, top], [top, below]):
        got = [c for c, _, _ in penalties(centres, edge, "rim", target)]
        np.testing.assert_allclose(got[0], below)
        np.testing.assert_allclose(got[1:], rim)


def test_the_solid_penalty_charges_a_held_block_that_overlaps_the_top_block():
    """Where the held block's centre puts it inside the top block (two cubes of edge b, in
    line: less than b apart across and, here, 3 cm along up), the solid shape charges 2 in the
    median and 95% of them at least 0.9, where the rim alone charges 0.33; at the target,
    up to 5 mm across and above it, it adds at most 0.05 to the rim. In a frame whose up is
    -y."""
    rng = np.random.default_rng(3)
    edge, target = 0.04, np.array([0.02, -0.05, 1.1])
    top = target + [0, edge, 0]
    inside = top + rng.uniform(-1, 1, (20000, 3)) * [edge, 0.03, edge]
    near = target + rng.uniform(-0.005, 0.005, (2000, 3)) * [1, 0, 1]
    near[:, 1] -= rng.uniform(0, 0.005, 2000)  # up to 5 mm above the target

    def penalty(points, shape):
        return cost_at(points, target, edge, [top], shape) - cost_at(points, target, edge)

    solid, rim = penalty(inside, "solid"), penalty(inside, "rim")
    assert np.median(solid) > 1.8 and np.quantile(solid, 0.05) > 0.9
    assert np.median(rim) < 0.4
    assert np.max(penalty(near, "solid") - penalty(near, "rim")) < 0.05
    with pytest.raises(ValueError, match="target"):
        penalties([top], edge, "solid")


def test_the_apis_step_costs_use_the_sessions_penalty_shape():
    from types import SimpleNamespace

    from server.api.routes.trials import step_costs

    edge, target = 0.04, [0.02, -0.05, 1.1]
    top = [0.02, -0.01, 1.1]
    graze = [0.068, -0.02, 1.1]  # beside the top block, under the target's height
    for shape in ("centres", "rim", "solid"):
        row = SimpleNamespace(
            target=target, obstacles=[top], config={"episode": {"tower_penalty": shape}}
        )
        got = step_costs(row, [graze, None, target])
        assert got[1] is None
        np.testing.assert_allclose(got[0::2], cost_at([graze, target], target, edge, [top], shape))
    old = SimpleNamespace(target=target, obstacles=[top], config={})  # stored before the setting
    assert step_costs(old, [graze]) == [float(cost_at(graze, target, edge, [top]))]
