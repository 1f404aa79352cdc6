"""Logger node: records topics to MCAP (ros2 profile, bytes as received) and streams the support
contributions to Rerun (an .rrd file and/or a viewer on loopback).

Subscribes (raw CDR) to each topic in ``topics`` (default: state, layout, support, status).

Parameters (config/logger.yaml): output (MCAP path), topics, rrd (path, "" for none), rerun_connect
(a viewer's gRPC URL such as rerun+http://127.0.0.1:9876/proxy, "" for none), compression (of the
chunks: zstd, lz4 or none), chunk_size and flush_interval (s; a chunk is closed and handed to the
OS once it holds chunk_size bytes of messages or has been open flush_interval s: a kill -9 loses at
most the chunk in progress, i.e. the messages of the last flush_interval (+0.25) s and never more
than chunk_size bytes; the default 512 KiB and 1 s lose ~0.1 s at 1 kHz), stop_after (exit once
this many states and as many support messages are recorded, less the states the decomposition
rejected or missed as its status reports them; 0: run until a signal), model ('default' or an
.osim: the skeleton of the Rerun 3D view), rerun_state_rate (Hz of wall time at most for the 3D
view: only those states are decoded; 0: no 3D), rerun_plot_rate (Hz of trial time kept in the Rerun
plots; 0: every frame), rerun_flush_timeout (s to wait at shutdown for the Rerun sinks; a viewer
that is not reachable then loses what it has not got, the .rrd file and the MCAP are complete),
split_duration and split_size (s of log time / bytes per file, 0: no limit; either one set: the
recording goes to OUTPUT_0.mcap, OUTPUT_1.mcap, … — rosbag2's naming —, each a complete bag that
starts with the current layout; for long live sessions, as the writer's index stays in memory until
its file is closed).

On SIGINT/SIGTERM the MCAP gets its summary and index and the .rrd is flushed.

A message's log time in the MCAP is its DDS reception time in this process (MessageInfo
received_timestamp; the clock time when taken if there is none), its publish time the sender's
source timestamp. While messages come, they are taken every TAKE_BATCH_S (several per wake-up).
"""
from __future__ import annotations

import os
import sys
import time

from .. import topics as T
from .common import (RateLimitedLog, SubscriptionWaiter, hot_path_supported,
                     info_callbacks_supported, qos_profile, run_node, take_queued)

DEFAULT_TOPICS = [T.STATE, T.LAYOUT, T.SUPPORT, T.STATUS]
TAKE_BATCH_S = 0.002  # while messages come, take them every 2 ms (one wake-up for several)


def _node_class():
    from rclpy.node import Node
    from rclpy.serialization import deserialize_message

    from .. import bag
    from ..messages import contributions_from_msg, layout_from_msg, ros_class, state_from_msg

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
            self.model_spec = str(p("model", "default").value)
            self.state_rate = float(p("rerun_state_rate", 50.0).value)
            plot_rate = float(p("rerun_plot_rate", 0.0).value)
            self.rerun_flush_timeout = float(p("rerun_flush_timeout", 2.0).value)
            os.makedirs(os.path.dirname(os.path.abspath(self.output)), exist_ok=True)
            flush_s = float(p("flush_interval", 1.0).value)
            # zstd (default) or lz4: lz4 costs this process far less CPU per chunk (bigger file)
            compression = str(p("compression", "zstd").value)
            # long recordings: a new file every split_duration s / split_size bytes (0: one file)
            split_s = float(p("split_duration", 0.0).value)
            split_b = int(p("split_size", 0).value)
            args = dict(chunk_size=chunk, max_chunk_duration_s=flush_s if flush_s > 0 else None,
                        compression=compression)
            try:
                if split_s or split_b:
                    self.writer = bag.SplitBagWriter(self.output, split_s, split_b, **args)
                else:
                    self.writer = bag.BagWriter(self.output, **args)
            except ValueError as e:
                raise SystemExit(f"logger: parameter compression / split_duration / split_size: "
                                 f"{e}") from None
            self._flushed_count = 0
            if flush_s > 0:  # also when no message comes: the last chunk must not stay open
                self.create_timer(min(flush_s, 0.25), self._flush_idle)
                self._flush_s, self._last_flush = flush_s, time.monotonic()
            self.counts = {t: 0 for t in self.topics}
            self.rerun = None
            if self.rrd or self.connect:
                from ..rerun_view import TIME, RerunSupport, blueprint, open_recording
                # a viewer wants small batches (latency); a file alone bigger ones (compact)
                live = bool(self.connect)
                rec = open_recording("gait_support", rrd=self.rrd or None,
                                     connect=self.connect or None,
                                     default_blueprint=blueprint(live=live, timeline=TIME))
                self.rerun = RerunSupport(rec, batch=50 if live else 500,
                                          max_latency_s=0.1 if live else 1.0,
                                          state_rate=self.state_rate or 0.0,
                                          plot_rate=plot_rate or None)
                self._rec = rec
            self._state_cls = ros_class(T.GAIT_STATE)
            self._last_state_wall = 0.0
            self._model_failed = False
            self._rerun_log = RateLimitedLog(self.get_logger())
            self.drain_max = int(p("drain_max", 50).value)
            self._subs_by_topic = {}
            self._handlers = {}  # topic -> handle(data, info)
            self._topic_of = {}  # id(subscription) -> topic
            self.subs = []  # last: everything they need is ready when messages come
            for topic in self.topics:
                msgtype = T.TYPES.get(topic)
                if msgtype is None:
                    raise SystemExit(f"logger: unknown topic {topic!r} (known: {sorted(T.TYPES)})")
                qos = T.qos_for(topic)
                self.writer.add_topic(topic, msgtype, qos)
                self.subs.append(self.create_subscription(
                    ros_class(msgtype), topic, self._callback(topic), qos_profile(topic), raw=True))
                self._subs_by_topic[topic] = self.subs[-1]
                self._topic_of[id(self.subs[-1])] = topic
            # run_node's hot path: the subscriptions waited on directly (hot_wait)
            self._waiter = SubscriptionWaiter(self, self.subs) if hot_path_supported() else None
            self._support_cls = ros_class(T.SUPPORT_CONTRIBUTIONS)
            self._layout_cls = ros_class(T.SUPPORT_LAYOUT)
            self.layouts = {}
            # stop_after counts the per-state streams: each must have every message
            self._streams = [t for t in (T.STATE, T.SUPPORT) if t in self.topics]
            self._status_cls = ros_class(T.DECOMPOSITION_STATUS)
            # states the decomposition rejected or knows it missed: no support message for them
            self._rejected = 0
            self.get_logger().info(f"recording {', '.join(self.topics)} to {self.output}"
                                   + (f", Rerun to {self.rrd or ''} {self.connect or ''}"
                                      if self.rerun else ""))

        def _callback(self, topic):
            def handle(data, info):
                # log time: when the message reached this process (DDS reception time), not
                # when this thread got to it; publish time: the sender's source timestamp
                now = time.time_ns()
                recv = pub = now
                if info is not None:
                    try:
                        r = int(info["received_timestamp"])
                        if 0 < r <= now:
                            recv = r
                        pub = int(info["source_timestamp"]) or recv
                    except (KeyError, TypeError, ValueError):
                        pass
                self.writer.write(topic, bytes(data), recv, pub)
                self.counts[topic] += 1
                if self.rerun is not None and topic in (T.LAYOUT, T.SUPPORT, T.STATE):
                    self._to_rerun(topic, data)
                if self.stop_after:
                    if topic == T.STATUS:
                        self._note_status(data)
                    if topic in self._streams or topic == T.STATUS:
                        self._check_done()

            self._handlers[topic] = handle

            if not info_callbacks_supported():  # EventsExecutor: no MessageInfo, one at a time
                return lambda data: handle(data, None)

            def cb(data, info):  # info required: rclpy passes MessageInfo only then
                handle(data, info)
                sub = self._subs_by_topic.get(topic)
                if sub is not None:  # what else is queued, in the same wake-up
                    for d, i in take_queued(sub, self.drain_max):
                        handle(d, i)
                        if getattr(self, "finished", False):
                            return
            return cb

        def hot_wait(self, timeout_s: float) -> None:
            """Take what each subscription has queued (at most drain_max a topic); if there was
            something, sleep TAKE_BATCH_S so that the next round finds several messages, else
            wait on the subscriptions themselves. An rmw wait costs 40-70 µs of CPU even when
            data is there, a take from an empty queue ~1.5 µs; a recorder can take its messages
            a few ms late, as their log time is their reception time."""
            if self._waiter is None:
                time.sleep(timeout_s)
                return
            if self._drain(self.subs):
                time.sleep(min(TAKE_BATCH_S, timeout_s))
                return
            self._drain(self._waiter.wait(timeout_s))

        def _drain(self, subs) -> int:
            n = 0
            for sub in subs:
                handle = self._handlers[self._topic_of[id(sub)]]
                for d, i in take_queued(sub, self.drain_max):
                    handle(d, i)
                    n += 1
                    if getattr(self, "finished", False):
                        return n
            return n

        def _note_status(self, data):
            """The decomposition's rejected-state count: those states have no support message."""
            try:
                m = deserialize_message(bytes(data), self._status_cls)
                self._rejected = max(self._rejected, int(m.states_rejected)
                                     + int(getattr(m, "states_missed", 0)))
            except Exception:  # noqa: BLE001 - a bad status message must not stop the recording
                pass

        def _check_done(self):
            n = self.stop_after
            if all(self.counts[t] + (self._rejected if t == T.SUPPORT else 0) >= n
                   for t in self._streams):
                self.finished = True

        def _state_to_rerun(self, data):
            """Decimated by wall time before decoding: only these states cost anything."""
            if self.state_rate <= 0 or self._model_failed:
                return
            now = time.monotonic()
            if now - self._last_state_wall < 1.0 / self.state_rate:
                return
            self._last_state_wall = now
            if self.rerun.model is None:
                try:
                    from ..model import load_model
                    self.rerun.model = load_model(self.model_spec)
                except Exception as e:  # noqa: BLE001 - no 3D view, the rest goes on
                    self._model_failed = True
                    self.get_logger().warning(f"rerun: no 3D view: model {self.model_spec}: {e}")
                    return
            st = state_from_msg(deserialize_message(bytes(data), self._state_cls))
            self.rerun.add_state(st)

        def _to_rerun(self, topic, data):
            try:
                if topic == T.STATE:
                    self._state_to_rerun(data)
                    return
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
                self._rerun_log.warning(f"rerun: {topic}: {e}", key=(topic, type(e).__name__))

        def _flush_idle(self):
            now = time.monotonic()
            n = self.writer.message_count
            if n == self._flushed_count:
                self._last_flush = now
            elif now - self._last_flush >= self._flush_s:
                self.writer.flush()
                self._flushed_count, self._last_flush = n, now

        def on_shutdown(self):
            self.writer.close()
            files = getattr(self.writer, "paths", None)
            where = f"{len(files)} files {files[0]} … {files[-1].name}" if files else self.output
            self.get_logger().info(
                f"{where}: " + ", ".join(f"{t} {n}" for t, n in self.counts.items()))
            if self.rerun is not None:
                try:
                    self.rerun.flush()
                    # bounded: a viewer that is gone (or never came) must not hold the node
                    self._rec.flush(timeout_sec=self.rerun_flush_timeout)
                except Exception as e:  # noqa: BLE001 - the MCAP is closed already
                    self.get_logger().warning(f"rerun: not everything was sent: {e}")

    return LoggerNode


def main(argv=None) -> int:
    return run_node(lambda args: _node_class()(), argv)


if __name__ == "__main__":
    sys.exit(main())
