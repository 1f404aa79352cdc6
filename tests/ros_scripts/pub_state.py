"""Publish samples.gait_state(INDEX) on /gait_support/state until a subscriber got it (test helper).

argv: INDEX [DURATION_S]. Waits for a subscriber, then publishes the state every 50 ms with a fresh
stamp for DURATION_S (default 5). Prints one JSON line per publish: {"stamp_ns": ...}.
"""
import json
import sys
import time

import rclpy
from rclpy.signals import SignalHandlerOptions

from gait_support import messages as M, samples, topics as T
from gait_support.nodes.common import qos_profile
from gait_support_msgs.msg import GaitState


def main():
    index = int(sys.argv[1])
    duration = float(sys.argv[2]) if len(sys.argv) > 2 else 5.0
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("test_pub_state")
    pub = node.create_publisher(GaitState, T.STATE, qos_profile(T.STATE))
    t0 = time.monotonic()
    while pub.get_subscription_count() < 1:
        if time.monotonic() - t0 > 30:
            print(json.dumps({"error": "no subscriber in 30 s"}), flush=True)
            return 3
        rclpy.spin_once(node, timeout_sec=0.01)
    print(json.dumps({"matched_after_s": time.monotonic() - t0}), flush=True)
    st = samples.gait_state(index)
    end = time.monotonic() + duration
    while time.monotonic() < end:
        st.stamp_ns = time.time_ns()
        msg = M.fill_ros_msg(GaitState(), M.state_to_fields(st))
        pub.publish(msg)
        print(json.dumps({"stamp_ns": st.stamp_ns}), flush=True)
        rclpy.spin_once(node, timeout_sec=0.05)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
