"""Decomposition node: GaitState in, support contributions out.

Subscribes  /gait_support/state   (gait_support_msgs/GaitState)
Publishes   /gait_support/layout  (SupportLayout, latched: the contributors, once per stream)
            /gait_support/support (SupportContributions, one per state)
            /gait_support/groups/<GROUP>[_<side>] (std_msgs/Float64: a group's share of the total
                                   vertical GRF, N — for plotters that know no custom message)
            /gait_support/status  (DecompositionStatus, 1 Hz and on every rejected state)

Parameters (config/decomposition.yaml): model ("default" or an .osim path), contact_model
(points | rolling | weld), threshold_bw, regularization, publish_groups, groups_rate (Hz of trial
time at most for the groups/* topics, default 100; 0: every frame; a group topic is published
only while it has a subscriber, checked every 0.5 s).

A bad state (lengths that disagree with the names, NaN/inf, unknown names, a state of another
model, a trial time that does not increase, arrays over 10 000 values) is dropped with a reason —
each kind of problem logged at once, then at most every 2 s — counted in DecompositionStatus
(states_rejected, last_error; published on every rejection) and the node goes on with the next
state; an unexpected error on a state is handled the same way (traceback logged once). The first
frame after a dropped or missed state is flagged STATUS_AFTER_GAP. Missed states are found from
the DDS publication sequence number of each publisher (a jump; or a first state numbered above 1:
this node started or was restarted mid-stream) and from holes in trial time; each is one ``gaps``.
stop_after counts the states handled (published + rejected) and those known missed.
DecompositionStatus (1 Hz, on every rejection and at shutdown) also counts states_missed.

At 1 kHz the node's own work per state must stay far below the engine's, so it skips rclpy's
message objects both ways: the state subscription is raw and a state of a layout already seen
(same names and lengths) is decoded from its CDR bytes by one gather (messages.GaitStateCdr; any
other state by rclpy and state_from_msg, which names what is wrong); a frame is written into a
pre-built CDR buffer (messages.SupportCdr, checked against rclpy's own message once per layout);
the group topics come from one matrix product. run_node calls ``hot_wait``, which waits on the
state subscription itself and takes every state queued; the executor (timers, services) spins
without waiting every 50 ms. At shutdown the node logs its thread's CPU time per state: the
engine's, the rest of the handling (and of it encoding and publishing the frame: across processes
mostly the UDP send), and the waiting.
"""
from __future__ import annotations

import os
import re
import sys
import time
import traceback

from .. import topics as T
from .common import (RateLimitedLog, SubscriptionWaiter, info_callbacks_supported, qos_profile,
                     run_node)

# the groups a plain subscriber can plot (seed Figs. 1, 3, 4): muscles by group and side
GROUP_TOPICS = ("DF", "GMAX", "VAS", "GMEDA", "GMEDP", "SOL", "GAS", "HAMS", "RF", "ADM",
                "ILPSO", "ERCSPN")
OTHER_TOPICS = {"GRAVITY": "gravity", "VELOCITY": "velocity", "LIG": "ligaments",
                "INERTIAL": "inertial"}


def _node_class():
    import struct

    import numpy as np
    from rclpy.node import Node
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import Float64

    from gait_support_msgs.msg import (DecompositionStatus, GaitState, SupportContributions,
                                       SupportLayout)

    from ..batch import CONTACT_OFFSET_WARN
    from ..decomposition import Decomposer
    from ..errors import InputError
    from ..messages import (CDR_LE, GaitStateCdr, SupportCdr, contributions_to_fields,
                            fill_ros_msg, header_fields, layout_to_fields, state_from_msg)
    from ..model import load_model

    STATUS_OK = SupportContributions.STATUS_OK
    STATUS_AFTER_GAP = SupportContributions.STATUS_AFTER_GAP
    F64_CDR = struct.Struct("<4sd")  # a std_msgs/Float64 in CDR: encapsulation header, data

    def full_state(data):
        """The GaitState of a message's CDR bytes by the full decoder (any layout, exact errors)."""
        return state_from_msg(deserialize_message(bytes(data), GaitState))

    def same_contributions(a, b) -> bool:
        """Two SupportContributions messages hold the same values (padding bytes may differ)."""
        for k in SupportContributions.get_fields_and_field_types():
            x, y = getattr(a, k), getattr(b, k)
            if k == "header":
                if (x.stamp.sec, x.stamp.nanosec, x.frame_id) != (y.stamp.sec, y.stamp.nanosec,
                                                                  y.frame_id):
                    return False
            elif isinstance(x, (list, tuple)) and (not x or isinstance(x[0], str)):
                if list(x) != list(y):
                    return False
            elif not np.array_equal(np.asarray(x, float), np.asarray(y, float), equal_nan=True):
                return False
        return True

    class DecompositionNode(Node):
        def __init__(self):
            super().__init__("gait_support_decomposition")
            p = self.declare_parameter
            self.model_spec = p("model", "default").value
            self.actuators = p("actuators", "").value  # .osim models: CMC actuator set or .sto
            self.contacts = p("contacts", "").value  # a contacts file (model.read_contacts)
            self.contact_model = p("contact_model", "points").value
            self.threshold_bw = float(p("threshold_bw", 0.01).value)
            self.regularization = float(p("regularization", 0.0).value)
            self.publish_groups = bool(p("publish_groups", True).value)
            # the plain Float64 group topics are for plotters: at most this often (Hz of trial
            # time; 0: every frame) — 30 publishes a frame cost ~0.3 ms, a third of 1 kHz's budget
            groups_rate = float(p("groups_rate", 100.0).value)
            self._groups_dt = 1.0 / groups_rate if groups_rate > 0 else 0.0
            self._last_group_t = -float("inf")
            self.stop_after = int(p("stop_after", 0).value)  # exit after this many states (0: never)
            self.finished = False  # set by stop_after: run_node ends the loop
            model = load_model(self.model_spec, self.actuators or None, self.contacts or None)
            self.dec = Decomposer(model, threshold_bw=self.threshold_bw,
                                  regularization=self.regularization,
                                  contact_model=self.contact_model)
            self.pub_support = self.create_publisher(SupportContributions, T.SUPPORT,
                                                     qos_profile(T.SUPPORT))
            self.pub_layout = self.create_publisher(SupportLayout, T.LAYOUT, qos_profile(T.LAYOUT))
            self.pub_status = self.create_publisher(DecompositionStatus, T.STATUS,
                                                    qos_profile(T.STATUS))
            # rclpy's EventsExecutor cannot hand over MessageInfo (SystemError in spin): then
            # missed states are found from holes in trial time only, not from sequence numbers
            self.with_info = info_callbacks_supported()
            cb = self._on_state_and_drain if self.with_info else (
                lambda msg: self.on_state(msg, None))
            self.drain_max = int(p("drain_max", 50).value)
            # Take states only once the frames have somewhere to go: a frame published before a
            # subscriber (the logger) has matched this new publisher is lost to it — and after a
            # restart the first frame is the one flagged STATUS_AFTER_GAP. States sent meanwhile
            # are counted as missed (sequence numbers) and the first one taken is flagged.
            self.wait_for_output = float(p("wait_for_output", 2.0).value)
            self.sub = None
            # raw: the CDR bytes, decoded by GaitStateCdr (rclpy's message objects cost ~0.3 ms a
            # state); the full decoder for a layout not seen before and for what it refuses
            self._sub_args = (GaitState, T.STATE, cb, qos_profile(T.STATE))
            self._sub_kw = {"raw": True}
            self._decoder = GaitStateCdr(full_state)
            self._waiter = None
            self._t_start = time.monotonic()
            self._sub_timer = self.create_timer(0.02, self._maybe_subscribe)
            self.layout_id = None
            self._layout = None  # the Layout object of layout_id (its id is a CRC: once)
            self._encoder = None  # SupportCdr of the layout (None: the rclpy message)
            self._group_pubs = {}
            self._group_index = None
            self._group_keys = ()  # group topics in the rows of _group_matrix
            self._group_matrix = None
            self.received = self.published = self.rejected = self.gaps = 0
            self.last_error = ""
            self._last_t = None
            self._dt = None
            self._gap = False
            self._seq_gap = False
            self._seq = {}  # publisher gid -> last publication sequence number
            self.missed = 0  # states known (by sequence number) never to have arrived
            self.has_missed_field = "states_missed" in \
                DecompositionStatus.get_fields_and_field_types()
            self._reject_log = RateLimitedLog(self.get_logger())  # each kind: ≤ 1 per 2 s
            self._gap_log = RateLimitedLog(self.get_logger())
            self._internal_logged = False
            self.model_name = model.name
            spec = str(self.model_spec)
            self._model_names = {model.name, spec, os.path.basename(spec),
                                 os.path.splitext(os.path.basename(spec))[0]}
            self._msg = SupportContributions()
            # CPU time of this thread: in on_state (all of a state's handling), in the engine
            self._cpu_states = self._cpu_engine = self._cpu_publish = 0.0  # (publish: and encode)
            self._cpu0 = time.thread_time()
            self.create_timer(1.0, self.publish_status)
            self._listened = set()
            self.create_timer(0.5, self._refresh_listeners)
            self.get_logger().info(
                f"model {model.name} ({len(model.muscles)} muscles, {model.n} coordinates), "
                f"contact model {self.contact_model}, enforcing points above "
                f"{self.threshold_bw:g} BW")

        # -- groups ----------------------------------------------------------------------------
        def _setup_groups(self, layout):
            self._group_index = {}
            if not self.publish_groups:
                return
            keys = {}
            for i, (k, g, s) in enumerate(zip(layout.kinds, layout.groups, layout.sides)):
                if k == "muscle" and g in GROUP_TOPICS:
                    keys.setdefault(f"{g}_{s}" if s else g, []).append(i)
                elif g in OTHER_TOPICS:
                    keys.setdefault(OTHER_TOPICS[g], []).append(i)
            for key, idx in keys.items():
                if key not in self._group_pubs:
                    self._group_pubs[key] = self.create_publisher(
                        Float64, f"{T.GROUPS_PREFIX}/{key}", qos_profile(T.SUPPORT))
                self._group_index[key] = np.array(idx, dtype=int)
            for key in ("total", "measured"):
                if key not in self._group_pubs:
                    self._group_pubs[key] = self.create_publisher(
                        Float64, f"{T.GROUPS_PREFIX}/{key}", qos_profile(T.SUPPORT))
            # every group sum of a frame in one product: rows = group topics, then "total"
            self._group_keys = tuple(self._group_index) + ("total",)
            G = np.zeros((len(self._group_keys), len(layout.names)))
            for r, key in enumerate(self._group_index):
                G[r, self._group_index[key]] = 1.0
            G[-1, :] = 1.0
            self._group_matrix = G
            self._refresh_listeners()

        def _refresh_listeners(self):
            """The group topics somebody subscribes to (a publish costs even with no reader)."""
            self._listened = {k for k, pub in self._group_pubs.items()
                              if pub.get_subscription_count() > 0}

        def _publish_groups(self, res):
            """The listened group topics of a frame: sums by one matrix product, each published
            as a Float64's CDR bytes (no message object)."""
            listened = self._listened
            if not listened:
                return
            sums = self._group_matrix @ res.fz_total
            pubs = self._group_pubs
            for key, v in zip(self._group_keys, sums.tolist()):
                if key in listened:
                    pubs[key].publish(F64_CDR.pack(b"\x00\x01\x00\x00", v))
            if "measured" in listened:
                pubs["measured"].publish(F64_CDR.pack(b"\x00\x01\x00\x00",
                                                      float(res.measured[2])))

        def _maybe_subscribe(self):
            waited = time.monotonic() - self._t_start
            if self.pub_support.get_subscription_count() == 0 and waited < self.wait_for_output:
                return
            self._sub_timer.cancel()
            self.destroy_timer(self._sub_timer)
            self.sub = self.create_subscription(*self._sub_args, **self._sub_kw)
            if self.with_info:
                self._waiter = SubscriptionWaiter(self, [self.sub])

        def hot_wait(self, timeout_s: float) -> None:
            """run_node's hot path: wait for states on the subscription itself and take every
            one queued (the executor spins only every few ms, for the timers and services)."""
            if self._waiter is None:
                time.sleep(timeout_s)
                return
            if self._waiter.wait(timeout_s):
                self._take_all()

        def _take_all(self) -> None:
            """Handle every state queued (at most drain_max), taken with the subscription's
            handle entered once (as take_queued does, a failing take means shutting down)."""
            sub = self.sub
            h, mt, raw, on_state = sub.handle, sub.msg_type, sub.raw, self.on_state
            try:
                h.__enter__()
            except Exception:  # noqa: BLE001 - shutting down: the executor takes over
                return
            try:
                for _ in range(self.drain_max):
                    try:
                        got = h.take_message(mt, raw)
                    except Exception:  # noqa: BLE001 - shutting down
                        return
                    if got is None:
                        return
                    on_state(*got)
                    if self.finished:
                        return
            finally:
                h.__exit__(None, None, None)

        # -- states ----------------------------------------------------------------------------
        def _check_sequence(self, info) -> None:
            """Missed states from the DDS publication sequence number of each publisher.

            A publisher's first sample is 1: a state with a higher number from a publisher not
            seen before means this node joined (or was restarted) mid-stream; a jump means
            samples were lost. Either marks a gap. A new publisher from sequence 1 is a new stream.
            """
            if not info:
                return
            seq = info.get("publication_sequence_number")
            gid = info.get("publisher_gid")
            if seq is None or not gid:
                return
            key = bytes(gid.get("data", b""))
            seq = int(seq)
            last = self._seq.get(key)
            if last is None:
                if seq > 1:
                    self._missed_gap(seq - 1, f"joined the stream at its state {seq}")
                elif self._seq or self._last_t is not None:
                    self.get_logger().info("a new publisher starts from its first state: "
                                           "new stream")
                    self._new_stream()
                if len(self._seq) > 64:
                    self._seq.clear()
            elif seq > last + 1:
                self._missed_gap(seq - last - 1, f"states {last + 1}..{seq - 1} never arrived")
            elif seq <= last:
                self._new_stream()
            self._seq[key] = seq

        def _missed_gap(self, n: int, why: str) -> None:
            self.missed += n
            self.gaps += 1
            self._gap = True
            self._seq_gap = True
            self._gap_log.warning(f"gap: {why} ({n} missed); the next frame is flagged "
                                  "STATUS_AFTER_GAP", key="gap")

        def _new_stream(self) -> None:
            self.dec.events.reset()
            self._last_t, self._dt = None, None
            self._last_group_t = -float("inf")

        def _check_model(self, st) -> None:
            if st.model and st.model not in self._model_names:
                raise InputError(f"model: the state is for {st.model!r}, this node decomposes "
                                 f"{self.model_name!r}")

        def _on_state_and_drain(self, msg, info):
            """One state, then the states already queued behind it (at most drain_max): one
            executor wake-up per burst instead of one per state — the SingleThreadedExecutor's
            wait set costs more than a frame's decomposition at 1 kHz."""
            self.on_state(msg, info)
            if not self.finished:
                self._take_all()

        def on_state(self, msg, info):
            t_in = time.thread_time()
            try:
                self._on_state(msg, info)
            finally:
                self._cpu_states += time.thread_time() - t_in

        def _on_state(self, msg, info):
            self.received += 1
            self._seq_gap = False
            try:
                self._check_sequence(info)
                if isinstance(msg, (bytes, bytearray, memoryview)):
                    # a state the fast decoder takes passes GaitState.validate (the engine
                    # validates again); None: the full decoder, which names the problem
                    st = self._decoder.decode(msg)
                    if st is None:
                        st = full_state(msg).validate()
                else:
                    st = state_from_msg(msg).validate()
                self._check_model(st)
                t = st.time
                if self._last_t is not None:
                    if t < self._last_t - 1.0:  # a new stream (replay restarted): start afresh
                        self.get_logger().info(f"trial time went back to {t:.3f} s: new stream")
                        self._new_stream()
                    elif t <= self._last_t:
                        raise InputError(f"trial_time: {t:.6f} s does not increase "
                                         f"(previous {self._last_t:.6f} s)")
                if (not self._gap and self._last_t is not None and self._dt
                        and t - self._last_t > 1.5 * self._dt):
                    self.gaps += 1  # a hole in trial time that no rejection or sequence explains
                    self._gap = True
                status = STATUS_AFTER_GAP if self._gap else STATUS_OK
                t_e = time.thread_time()
                try:
                    res = self.dec.decompose(st, status=status)
                finally:
                    t_x = time.thread_time()
                    self._cpu_engine += t_x - t_e
            except (InputError, ValueError) as e:
                self._reject(str(e))
                return
            except Exception as e:  # noqa: BLE001 - a state must never stop the node
                self._internal_error(e)
                return
            if res.contact_offset > CONTACT_OFFSET_WARN:
                self._reject_log.warning(
                    f"contact_positions: point {res.contact_offset_point} lies "
                    f"{100 * res.contact_offset:.1f} cm from the model's at t = {t:.4f} s: the "
                    "states were made with other contact points (parameter contacts)",
                    key="contact_offset")
            if self._last_t is not None:
                self._dt = t - self._last_t if self._dt is None else min(self._dt, t - self._last_t)
            self._last_t = t
            self._gap = False
            try:
                self._publish(res, st, t)
            except Exception as e:  # noqa: BLE001 - a frame that cannot be sent is dropped
                self._internal_error(e)
            self._cpu_publish += time.thread_time() - t_x
            self._maybe_finish()

        def _internal_error(self, e: Exception) -> None:
            if not self._internal_logged:
                self.get_logger().error("unexpected error on a state (dropped; the node goes "
                                        f"on):\n{traceback.format_exc()}")
                self._internal_logged = True
            self._reject(f"internal error: {type(e).__name__}: {e}")

        def _publish(self, res, st, t) -> None:
            lay = res.layout
            if lay is not self._layout and lay != self._layout:
                if lay.layout_id != self.layout_id:
                    self.pub_layout.publish(fill_ros_msg(SupportLayout(),
                                                         layout_to_fields(lay, st.stamp_ns)))
                    self.layout_id = lay.layout_id
                    self._setup_groups(lay)
                self._layout = lay
                self._encoder = self._make_encoder(res, st.stamp_ns)
            if self._encoder is not None:
                data = self._encoder.encode(res, st.stamp_ns)
                h = self.pub_support.handle  # (rclpy's publish() checks the type first)
                with h:
                    h.publish_raw(data)
            else:
                self.pub_support.publish(fill_ros_msg(self._msg,
                                                      contributions_to_fields(res, st.stamp_ns)))
            self.published += 1
            if self._group_index and (t - self._last_group_t >= self._groups_dt - 1e-9
                                      or t < self._last_group_t):
                self._last_group_t = t
                try:
                    self._publish_groups(res)
                except Exception as e:  # noqa: BLE001 - the frame itself went out
                    self._reject_log.warning(f"groups not published: {type(e).__name__}: {e}",
                                             key="groups")

        def _make_encoder(self, res, stamp_ns):
            """A SupportCdr for this layout if it writes this frame as rclpy would, else None
            (the rclpy message then: slower, never different)."""
            try:
                enc = SupportCdr(res.layout)
                data = enc.encode(res, stamp_ns)
                ref = fill_ros_msg(SupportContributions(), contributions_to_fields(res, stamp_ns))
                if data[:2] == CDR_LE and same_contributions(
                        deserialize_message(data, SupportContributions), ref):
                    return enc
            except Exception as e:  # noqa: BLE001 - the rclpy message will do
                self.get_logger().warning(f"support frames by rclpy messages: {e}")
                return None
            self.get_logger().warning("support frames by rclpy messages (the CDR writer "
                                      "disagrees with rclpy)")
            return None

        def _maybe_finish(self):
            # stop_after counts every state handled, published or rejected, and those that
            # are known (by sequence number) never to have arrived
            if self.stop_after and (self.published + self.rejected + self.missed
                                    >= self.stop_after):
                self.finished = True

        def _reject(self, why: str):
            self.rejected += 1
            self._gap = True
            self.last_error = why[:500]
            key = re.sub(r"\[.*\]|'.*'|-?\d+(\.\d+)?(e-?\d+)?", "#", why)[:120]  # kind of problem
            self._reject_log.warning(f"state rejected: {why[:500]}", key=key)
            self.publish_status()
            self._maybe_finish()

        def publish_status(self):
            m = DecompositionStatus()
            fill_ros_msg(m, {"header": header_fields(time.time_ns()),
                             "states_received": self.received, "frames_published": self.published,
                             "states_rejected": self.rejected, "gaps": self.gaps,
                             "last_error": self.last_error,
                             **({"states_missed": self.missed} if self.has_missed_field else {})})
            self.pub_status.publish(m)

        def on_shutdown(self):
            from .replay import _wait_acked
            _wait_acked(self.pub_support, 1.0)  # the last frames reach the recorder
            try:  # and the final counts (a recorder's stop_after counts rejected and missed)
                self.publish_status()
                _wait_acked(self.pub_status, 0.5)
            except Exception:  # noqa: BLE001 - shutting down
                pass
            self.get_logger().info(f"{self.received} states received, {self.published} frames "
                                   f"published, {self.rejected} rejected, {self.gaps} gaps, "
                                   f"{self.missed} states missed")
            n = self.received
            if n:
                total = time.thread_time() - self._cpu0
                self.get_logger().info(
                    f"CPU of the node's thread per state received: {1e6 * total / n:.0f} µs, "
                    f"of which the engine {1e6 * self._cpu_engine / n:.0f} µs, the rest of the "
                    f"state's handling {1e6 * (self._cpu_states - self._cpu_engine) / n:.0f} µs "
                    f"(encoding and publishing the frame {1e6 * self._cpu_publish / n:.0f} µs), "
                    f"waiting and the executor {1e6 * (total - self._cpu_states) / n:.0f} µs; "
                    f"states decoded fast {self._decoder.fast}, in full {self._decoder.slow}; "
                    f"frames written {'as CDR' if self._encoder else 'by rclpy'}")

    return DecompositionNode


def main(argv=None) -> int:
    return run_node(lambda args: _node_class()(), argv)


if __name__ == "__main__":
    sys.exit(main())
