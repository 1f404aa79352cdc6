"""Receive one GaitState on /gait_support/state and pickle it with its receive time (test helper).

argv: OUT_PATH [TIMEOUT_S]. Exit 0 when one was received, 3 on timeout.
"""
import pickle
import sys
import time

import rclpy
from rclpy.signals import SignalHandlerOptions

from gait_support import messages as M, topics as T
from gait_support.nodes.common import qos_profile
from gait_support_msgs.msg import GaitState


def main():
    out = sys.argv[1]
    timeout = float(sys.argv[2]) if len(sys.argv) > 2 else 30.0
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("test_sub_state")
    got = []

    def cb(msg):
        if not got:
            got.append((time.time_ns(), M.state_from_msg(msg)))

    node.create_subscription(GaitState, T.STATE, cb, qos_profile(T.STATE))
    t0 = time.monotonic()
    while not got and time.monotonic() - t0 < timeout:
        rclpy.spin_once(node, timeout_sec=0.05)
    node.destroy_node()
    rclpy.try_shutdown()
    if not got:
        return 3
    with open(out, "wb") as f:
        pickle.dump({"recv_ns": got[0][0], "state": got[0][1]}, f)
    return 0


if __name__ == "__main__":
    sys.exit(main())
