"""The graph harness (dmp_handover.testing.harness): the stepped clock and the topic plumbing
the robustness tests, the stress run and the soak rely on, dispatched directly and by the
executor alike."""

from __future__ import annotations

import pytest

from dmp_handover.testing.harness import PERIOD_NS, START_NS, SimHarness, stamp_ns

pytestmark = pytest.mark.ros


@pytest.mark.parametrize("direct", [False, True])
def test_each_step_moves_the_clock_one_period_and_delivers_what_was_published(direct):
    from geometry_msgs.msg import PoseStamped
    from rosgraph_msgs.msg import Clock

    with SimHarness(nodes=["lwr_driver"], direct=direct) as h:
        clocks = h.collect("/clock", Clock)
        hands = h.collect("human/hand", PoseStamped)
        h.start()
        h.step(4)
        assert h.steps == 5 and h.now_ns == START_NS + 5 * PERIOD_NS
        # every step's /clock arrives before the next step (no callback left pending)
        assert [stamp_ns(c.clock) for c in clocks] == [START_NS + k * PERIOD_NS
                                                       for k in range(1, 6)]
        hand = PoseStamped()
        h.stamp(hand.header)
        h.publish("human/hand", hand)
        h.step()
        assert [stamp_ns(m.header.stamp) for m in hands] == [START_NS + 5 * PERIOD_NS]
        assert h.exceptions == []


def test_a_callback_error_is_collected_with_its_node_when_not_raised():
    from std_msgs.msg import Empty

    with SimHarness(nodes=["lwr_driver"], raise_exceptions=False) as h:
        def fail(_msg):
            raise ValueError("bad message")

        h.subscribe("boom", Empty, fail)
        h.start()
        h.publish("boom", Empty())
        h.step()
        assert h.exceptions == [("harness_probe", "ValueError: bad message")]
