"""Decomposition node: GaitState in, support contributions out.

Subscribes  /gait_support/state   (gait_support_msgs/GaitState)
Publishes   /gait_support/layout  (SupportLayout, latched: the contributors, once per stream)
            /gait_support/support (SupportContributions, one per state)
            /gait_support/groups/<GROUP>[_<side>] (std_msgs/Float64: a group's share of the total
                                   vertical GRF, N — for plotters that know no custom message)
            /gait_support/status  (DecompositionStatus, 1 Hz and on every rejected state)

Parameters (config/decomposition.yaml): model ("default" or an .osim path), contact_model
(points | rolling | weld), threshold_bw, regularization, publish_groups.

A bad state is dropped with a reason (rate-limited log, status topic) and the node goes on; the
first frame after a dropped or missed state is flagged STATUS_AFTER_GAP.
"""
from __future__ import annotations

import sys
import time

from .. import topics as T
from .common import qos_profile, run_node

# the groups a plain subscriber can plot (seed Figs. 1, 3, 4): muscles by group and side
GROUP_TOPICS = ("DF", "GMAX", "VAS", "GMEDA", "GMEDP", "SOL", "GAS", "HAMS", "RF", "ADM",
                "ILPSO", "ERCSPN")
OTHER_TOPICS = {"GRAVITY": "gravity", "VELOCITY": "velocity", "LIG": "ligaments",
                "INERTIAL": "inertial"}


def _node_class():
    import numpy as np
    from rclpy.node import Node
    from std_msgs.msg import Float64

    from gait_support_msgs.msg import (DecompositionStatus, GaitState, SupportContributions,
                                       SupportLayout)

    from ..decomposition import Decomposer
    from ..errors import InputError
    from ..messages import (contributions_to_fields, fill_ros_msg, header_fields,
                            layout_to_fields, state_from_msg)
    from ..model import load_model

    class DecompositionNode(Node):
        def __init__(self):
            super().__init__("gait_support_decomposition")
            p = self.declare_parameter
            self.model_spec = p("model", "default").value
            self.actuators = p("actuators", "").value  # .osim models: CMC actuator set or .sto
            self.contact_model = p("contact_model", "points").value
            self.threshold_bw = float(p("threshold_bw", 0.01).value)
            self.regularization = float(p("regularization", 0.0).value)
            self.publish_groups = bool(p("publish_groups", True).value)
            self.stop_after = int(p("stop_after", 0).value)  # exit after this many frames (0: never)
            model = load_model(self.model_spec, self.actuators or None)
            self.dec = Decomposer(model, threshold_bw=self.threshold_bw,
                                  regularization=self.regularization,
                                  contact_model=self.contact_model)
            self.pub_support = self.create_publisher(SupportContributions, T.SUPPORT,
                                                     qos_profile(T.SUPPORT))
            self.pub_layout = self.create_publisher(SupportLayout, T.LAYOUT, qos_profile(T.LAYOUT))
            self.pub_status = self.create_publisher(DecompositionStatus, T.STATUS,
                                                    qos_profile(T.STATUS))
            self.sub = self.create_subscription(GaitState, T.STATE, self.on_state,
                                                qos_profile(T.STATE))
            self.layout_id = None
            self._group_pubs = {}
            self._group_index = None
            self.received = self.published = self.rejected = self.gaps = 0
            self.last_error = ""
            self._last_log = 0.0
            self._suppressed = 0
            self._last_t = None
            self._dt = None
            self._gap = False
            self._msg = SupportContributions()
            self.create_timer(1.0, self.publish_status)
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

        def _publish_groups(self, res):
            msg = Float64()
            for key, idx in self._group_index.items():
                msg.data = float(res.fz_total[idx].sum())
                self._group_pubs[key].publish(msg)
            if self.publish_groups:
                msg.data = float(res.fz_total.sum())
                self._group_pubs["total"].publish(msg)
                msg.data = float(res.measured[2])
                self._group_pubs["measured"].publish(msg)

        # -- states ----------------------------------------------------------------------------
        def on_state(self, msg):
            self.received += 1
            try:
                st = state_from_msg(msg)
                t = st.time
                if self._last_t is not None:
                    if t < self._last_t - 1.0:  # a new stream (replay restarted): start afresh
                        self.get_logger().info(f"trial time went back to {t:.3f} s: new stream")
                        self.dec.events.reset()
                        self._last_t, self._dt = None, None
                    elif t <= self._last_t:
                        raise InputError(f"trial_time: {t:.6f} s does not increase "
                                         f"(previous {self._last_t:.6f} s)")
                if self._last_t is not None and self._dt and t - self._last_t > 1.5 * self._dt:
                    self._gap = True
                    self.gaps += 1
                status = 1 if self._gap else 0
                res = self.dec.decompose(st, status=status)
            except (InputError, ValueError) as e:
                self._reject(str(e))
                return
            if self._last_t is not None:
                self._dt = t - self._last_t if self._dt is None else min(self._dt, t - self._last_t)
            self._last_t = t
            self._gap = False
            lay = res.layout
            if lay.layout_id != self.layout_id:
                self.pub_layout.publish(fill_ros_msg(SupportLayout(),
                                                     layout_to_fields(lay, st.stamp_ns)))
                self.layout_id = lay.layout_id
                self._setup_groups(lay)
            self.pub_support.publish(fill_ros_msg(self._msg, contributions_to_fields(res,
                                                                                     st.stamp_ns)))
            self.published += 1
            if self._group_index:
                self._publish_groups(res)
            if self.stop_after and self.published >= self.stop_after:
                self.finished = True

        def _reject(self, why: str):
            self.rejected += 1
            self._gap = True
            self.last_error = why
            now = time.monotonic()
            if now - self._last_log > 2.0:  # rate-limited
                extra = f" (and {self._suppressed} more since)" if self._suppressed else ""
                self.get_logger().warning(f"state rejected: {why}{extra}")
                self._last_log, self._suppressed = now, 0
            else:
                self._suppressed += 1
            self.publish_status()

        def publish_status(self):
            m = DecompositionStatus()
            fill_ros_msg(m, {"header": header_fields(time.time_ns()),
                             "states_received": self.received, "frames_published": self.published,
                             "states_rejected": self.rejected, "gaps": self.gaps,
                             "last_error": self.last_error})
            self.pub_status.publish(m)

        def on_shutdown(self):
            self.get_logger().info(f"{self.received} states received, {self.published} frames "
                                   f"published, {self.rejected} rejected, {self.gaps} gaps")

    return DecompositionNode


def main(argv=None) -> int:
    return run_node(lambda args: _node_class()(), argv)


if __name__ == "__main__":
    sys.exit(main())
