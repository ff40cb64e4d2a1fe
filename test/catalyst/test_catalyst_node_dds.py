"""catalyst_node over DDS: /engine/state in, /catalyst/state out, one per step.

Success means: for each published step the node answers with the same step, the appendix-D efficiencies at
afr_cylinder (table point and interpolated values), and the running means of the samples so far; a step with an
excluded flag is published but left out of the means.
"""
import sys

import pytest

pytestmark = pytest.mark.dds
pytest.importorskip("afr_hil_msgs.msg")
sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parent.parent / "bag"))
from dds_inproc import InProc, wait_log  # noqa: E402


def test_catalyst_node_publishes_efficiencies_and_means(launch, node_cmd, ros_env, ros_domain_id):
    from afr_hil_msgs.msg import CatalystState, EngineState

    proc = launch(node_cmd("catalyst_node", "catalyst_node", "--ros-args", "-p", "exclude_flags:=2"),
                  name="catalyst")
    wait_log(proc, "catalyst_node: afr_source=cylinder")
    p = InProc(ros_domain_id, ros_env, "cat_test")
    got, everything = {}, []
    try:
        pub = p.node.create_publisher(EngineState, "/engine/state", p.qos())
        p.node.create_subscription(CatalystState, "/catalyst/state",
                                   lambda m: (got.setdefault(m.step, m), everything.append(m)), p.qos())
        p.spin_until(lambda: pub.get_subscription_count() > 0 and p.node.count_publishers("/catalyst/state") > 0,
                     20, "catalyst_node match")
        p.spin_for(0.3)
        # step: (afr, flags). 14.664 -> NOx 98 (table point); 14.6665 -> NOx 96 (quarter way to 14.674 / 90).
        # Step 1 is re-published (plant republish, lockstep rule 4) with another AFR: the node must repeat its
        # cached answer and not average it again.
        plan = [(0, 14.664, 0), (1, 14.6665, 0), (1, 14.0, 0), (2, 16.0, 2), (3, 31.0, 0)]
        for i, (k, afr, flags) in enumerate(plan):
            m = EngineState()
            m.step, m.afr_cylinder, m.lambda_cylinder, m.flags = k, afr, afr / 14.7, flags
            m.lambda_sensor = 1.0
            pub.publish(m)
            p.spin_until(lambda: len(everything) == i + 1, 10, f"catalyst answer {i} (step {k})")
    finally:
        p.close()
    assert got[0].nox_efficiency_pct == pytest.approx(98.0) and got[0].samples == 1
    assert got[1].nox_efficiency_pct == pytest.approx(96.0) and got[1].nox_mean_pct == pytest.approx(97.0)
    assert everything[2].step == 1 and everything[2].nox_efficiency_pct == pytest.approx(96.0)
    assert everything[2].samples == 2
    assert got[2].samples == 2 and got[2].nox_mean_pct == pytest.approx(97.0)  # fuel-cut step not averaged
    assert (got[3].nox_efficiency_pct, got[3].hc_efficiency_pct, got[3].co_efficiency_pct) == (0.0, 93.0, 99.7)
    assert got[3].samples == 3 and got[3].nox_mean_pct == pytest.approx((98.0 + 96.0 + 0.0) / 3)
    assert got[3].afr == pytest.approx(31.0)
