"""Logger node: records topics to MCAP (ros2 profile, bytes as received) and streams the support
contributions to Rerun (an .rrd file and/or a viewer on loopback).

Subscribes (raw CDR) to each topic in ``topics`` (default: state, layout, support, status).

Parameters (config/logger.yaml): output (MCAP path), topics, rrd (path, "" for none),
rerun_connect (a viewer's gRPC URL such as rerun+http://127.0.0.1:9876/proxy, "" for none),
chunk_size (bytes: at most this much is lost on kill -9), stop_after (exit once this many support
messages are recorded; 0: run until a signal).

On SIGINT/SIGTERM the MCAP gets its summary and index and the .rrd is flushed.
"""
from __future__ import annotations

import os
import sys
import time

from .. import topics as T
from .common import qos_profile, run_node

DEFAULT_TOPICS = [T.STATE, T.LAYOUT, T.SUPPORT, T.STATUS]


def _node_class():
    from rclpy.node import Node
    from rclpy.serialization import deserialize_message

    from .. import bag
    from ..messages import contributions_from_msg, layout_from_msg, ros_class

    class LoggerNode(Node):
        def __init__(self):
            super().__init__("gait_support_logger")
            p = self.declare_parameter
            self.output = p("output", "out/support.mcap").value
            self.topics = list(p("topics", DEFAULT_TOPICS).value)
            self.rrd = p("rrd", "").value
            self.connect = p("rerun_connect", "").value
            chunk = int(p("chunk_size", bag.DEFAULT_CHUNK_SIZE).value)
            self.stop_after = int(p("stop_after", 0).value)
            os.makedirs(os.path.dirname(os.path.abspath(self.output)), exist_ok=True)
            self.writer = bag.BagWriter(self.output, chunk_size=chunk)
            self.counts = {t: 0 for t in self.topics}
            self.subs = []
            for topic in self.topics:
                msgtype = T.TYPES.get(topic)
                if msgtype is None:
                    raise SystemExit(f"logger: unknown topic {topic!r} (known: {sorted(T.TYPES)})")
                qos = T.qos_for(topic)
                self.writer.add_topic(topic, msgtype, qos)
                self.subs.append(self.create_subscription(
                    ros_class(msgtype), topic, self._callback(topic), qos_profile(topic), raw=True))
            self.rerun = None
            if self.rrd or self.connect:
                from ..rerun_view import RerunSupport, open_recording
                rec = open_recording("gait_support", rrd=self.rrd or None,
                                     connect=self.connect or None)
                self.rerun = RerunSupport(rec)
                self._rec = rec
            self._support_cls = ros_class(T.SUPPORT_CONTRIBUTIONS)
            self._layout_cls = ros_class(T.SUPPORT_LAYOUT)
            self.layouts = {}
            self.get_logger().info(f"recording {', '.join(self.topics)} to {self.output}"
                                   + (f", Rerun to {self.rrd or ''} {self.connect or ''}"
                                      if self.rerun else ""))

        def _callback(self, topic):
            def cb(data, info=None):
                now = time.time_ns()
                pub = now
                if info is not None:
                    try:
                        pub = int(info["source_timestamp"]) or now
                    except (KeyError, TypeError):
                        pass
                self.writer.write(topic, bytes(data), now, pub)
                self.counts[topic] += 1
                if self.rerun is not None and topic in (T.LAYOUT, T.SUPPORT):
                    self._to_rerun(topic, data)
                if self.stop_after and topic == T.SUPPORT and \
                        self.counts[topic] >= self.stop_after:
                    self.finished = True
            return cb

        def _to_rerun(self, topic, data):
            try:
                if topic == T.LAYOUT:
                    lay = layout_from_msg(deserialize_message(bytes(data), self._layout_cls))
                    self.layouts[lay.layout_id] = lay
                    return
                msg = deserialize_message(bytes(data), self._support_cls)
                lay = self.layouts.get(int(msg.layout_id))
                if lay is None:
                    return  # its layout has not arrived yet
                self.rerun.add_frame(contributions_from_msg(msg, lay))
            except Exception as e:  # a bad message must not stop the recording
                self.get_logger().warning(f"rerun: {topic}: {e}", throttle_duration_sec=2.0)

        def on_shutdown(self):
            self.writer.close()
            if self.rerun is not None:
                self.rerun.flush()
                self._rec.flush()
            self.get_logger().info(
                f"{self.output}: " + ", ".join(f"{t} {n}" for t, n in self.counts.items()))

    return LoggerNode


def main(argv=None) -> int:
    return run_node(lambda args: _node_class()(), argv)


if __name__ == "__main__":
    sys.exit(main())
