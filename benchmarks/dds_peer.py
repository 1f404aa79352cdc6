"""One side of the DDS benchmark: `pub RATE_HZ SECONDS` or `sub EXECUTOR SECONDS OUT.json`.

The publisher stamps each GaitState with time.time_ns() just before publish; the subscriber records
receive time - stamp (same clock, same machine).
"""
import json
import sys
import time

import rclpy
from rclpy.signals import SignalHandlerOptions

from gait_support import messages as M, samples, topics as T
from gait_support.nodes.common import make_executor, qos_profile
from gait_support_msgs.msg import GaitState


def pub(rate_hz, seconds):
    node = rclpy.create_node("bench_pub")
    p = node.create_publisher(GaitState, T.STATE, qos_profile(T.STATE))
    t0 = time.monotonic()
    while p.get_subscription_count() < 1 and time.monotonic() - t0 < 30:
        time.sleep(0.01)
    time.sleep(0.5)
    msgs = [M.fill_ros_msg(GaitState(), M.state_to_fields(samples.gait_state(i))) for i in range(100)]
    period = 1.0 / rate_hz if rate_hz > 0 else 0.0
    n = failed = 0
    start = time.perf_counter()
    next_t = start
    while time.perf_counter() - start < seconds:
        m = msgs[n % 100]
        ns = time.time_ns()
        m.header.stamp.sec, m.header.stamp.nanosec = ns // 10**9, ns % 10**9
        try:
            p.publish(m)
        except Exception:  # reliable writer's history full for longer than its blocking time
            failed += 1
            time.sleep(0.001)
            continue
        n += 1
        if period:
            next_t += period
            d = next_t - time.perf_counter()
            if d > 0:
                time.sleep(d)
    print(json.dumps({"sent": n, "failed": failed, "seconds": time.perf_counter() - start}),
          flush=True)
    time.sleep(1.0)
    node.destroy_node()


def sub(kind, seconds, out):
    node = rclpy.create_node("bench_sub")
    lat = []

    def cb(m):
        lat.append(time.time_ns() - (m.header.stamp.sec * 10**9 + m.header.stamp.nanosec))

    node.create_subscription(GaitState, T.STATE, cb, qos_profile(T.STATE))
    ex = make_executor(kind)
    ex.add_node(node)
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    with open(out, "w") as f:
        json.dump(lat, f)
    ex.shutdown()
    node.destroy_node()


if __name__ == "__main__":
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    if sys.argv[1] == "pub":
        pub(float(sys.argv[2]), float(sys.argv[3]))
    else:
        sub(sys.argv[2], float(sys.argv[3]), sys.argv[4])
    rclpy.try_shutdown()
