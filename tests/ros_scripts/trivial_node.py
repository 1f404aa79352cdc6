"""A trivial node run by gait_support.nodes.common.run_node (shutdown test helper).

It publishes a GaitState-sized std_msgs/Float64MultiArray at 1 kHz from a timer and receives it
itself, so a signal usually lands while a callback runs. Prints "ready" after its first receive.
argv: [--executor single|events]
"""
import sys

from rclpy.node import Node
from std_msgs.msg import Float64MultiArray

from gait_support.nodes.common import qos_profile, run_node


class Trivial(Node):
    def __init__(self, argv):
        super().__init__("trivial_node")
        self.pub = self.create_publisher(Float64MultiArray, "/gait_support_test/echo", qos_profile("x"))
        self.create_subscription(Float64MultiArray, "/gait_support_test/echo", self.on_msg,
                                 qos_profile("x"))
        self.msg = Float64MultiArray(data=[float(i) for i in range(300)])
        self.create_timer(0.001, self.tick)
        self.received = 0

    def tick(self):
        self.pub.publish(self.msg)

    def on_msg(self, msg):
        self.received += 1
        if self.received == 1:
            print("ready", flush=True)

    def on_shutdown(self):
        print(f"received {self.received}", flush=True)


def main(argv=None):
    argv = list(sys.argv if argv is None else argv)
    executor = "single"
    if "--executor" in argv:
        executor = argv[argv.index("--executor") + 1]
    return run_node(Trivial, argv, executor=executor)


if __name__ == "__main__":
    sys.exit(main())
