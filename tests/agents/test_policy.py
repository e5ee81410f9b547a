"""The TSWAP trade rule both execution modes use (agents/policy.py)."""

import math

from reformation.agents.policy import better_traded


def test_a_trade_must_lower_the_total_or_keep_it_and_lower_the_longer():
    assert better_traded((5.0, 1.0), (1.0, 2.0))            # total 6 -> 3
    assert better_traded((4.0, 2.0), (3.0, 3.0))            # total kept, longest 4 -> 3
    assert not better_traded((3.0, 3.0), (4.0, 2.0))        # total kept, longest raised
    assert not better_traded((1.0, 2.0), (5.0, 1.0))        # total raised
    assert not better_traded((1.0, 2.0), (1.0, 2.0))        # nothing gained


def test_no_trade_towards_a_goal_out_of_reach():
    assert not better_traded((5.0, 5.0), (math.inf, 1.0))
