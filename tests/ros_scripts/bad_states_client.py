"""Send good and bad GaitStates to a decomposition node and report what came back (test helper).

argv: OUT_JSON [TIMEOUT_S]. Good states are the synthetic walk (tests/walk.py, default model);
after every few a bad one (or a burst of bad ones) of each kind is sent. Waits until every good
state has its SupportContributions and the status counts every bad one (or the timeout), then
writes {"plan": [[kind, trial_time], ...], "support": [[trial_time, status], ...],
"status": {...latest DecompositionStatus...}} to OUT_JSON. Exit 0, or 3 if nothing matched.
"""
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import rclpy
from rclpy.signals import SignalHandlerOptions

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gait_support import messages as M, topics as T  # noqa: E402
from gait_support.nodes.common import qos_profile  # noqa: E402
from gait_support_msgs.msg import (DecompositionStatus, GaitState,  # noqa: E402
                                   SupportContributions)
from graph_helpers import walk_states  # noqa: E402

HUGE = 200_000


def bad_variants(good, prev_t):
    """(kind, fields) of each kind of bad state, made from a good state."""
    t = prev_t + 1e-4  # between two good states: only what is named is wrong

    def f(**changes):
        d = M.state_to_fields(good)
        d["trial_time"] = t
        d.update(changes)
        return d

    n = len(good.coordinate_names)
    names = list(good.coordinate_names)
    out = []
    out.append(("length", f(q=good.q[:-1])))
    qd = good.qd.copy()
    qd[3] = math.nan
    out.append(("nan", f(qd=qd)))
    mf = good.muscle_forces.copy()
    mf[0] = math.inf
    out.append(("inf", f(muscle_forces=mf)))
    out.append(("unknown_coordinate", f(coordinate_names=names[:5] + ["no_such_coordinate"]
                                        + names[6:])))
    out.append(("unknown_muscle", f(muscle_names=["no_such_muscle"]
                                    + list(good.muscle_names[1:]))))
    out.append(("repeated_time", f(trial_time=prev_t)))
    out.append(("time_backwards", f(trial_time=prev_t - 0.002)))
    out.append(("huge_arrays", f(q=np.zeros(HUGE), qd=np.zeros(HUGE), qdd=np.zeros(HUGE))))
    big = 20_000
    out.append(("huge_names", f(coordinate_names=[f"c{i}" for i in range(big)],
                                q=np.zeros(big), qd=np.zeros(big), qdd=np.zeros(big))))
    out.append(("other_model", f(model="gait2392_simbody.osim")))
    out.append(("negative_body_weight", f(body_weight=-1.0)))
    out.append(("no_contact", f(contact_points=[], foot_loads=[])))
    out.append(("repeated_names", f(coordinate_names=[names[0]] + names[:n - 1])))
    out.append(("nan_time", f(trial_time=math.nan)))
    d = f()
    d["contact_points"][0]["force"] = [0.0, 0.0, math.nan]
    out.append(("contact_nan", d))
    return out


def main():
    out_path = sys.argv[1]
    timeout = float(sys.argv[2]) if len(sys.argv) > 2 else 60.0
    goods = walk_states(duration=0.5, rate=200.0)
    plan = []  # (kind, fields)
    kinds = None
    prev = None
    k = 0
    for i, g in enumerate(goods):
        if prev is not None and i % 5 == 0:
            variants = bad_variants(g, prev.time)
            kinds = kinds or [v[0] for v in variants]
            if k < len(variants):
                plan.append(variants[k])
            elif k == len(variants):  # a burst of one kind: logged once, all counted
                plan += [(f"burst_nan_{j}", variants[1][1]) for j in range(20)]
            k += 1
        # (the good states' contact positions 5 cm off the model's points: decomposed as they
        # are, reported in the node's log — states made with another contacts file)
        fields = M.state_to_fields(g)
        for c in fields["contact_points"]:
            c["position"] = [c["position"][0] + 0.05, c["position"][1], c["position"][2]]
        plan.append(("good", fields))
        prev = g

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("test_bad_states_client")
    pub = node.create_publisher(GaitState, T.STATE, qos_profile(T.STATE))
    support, statuses = [], []
    node.create_subscription(SupportContributions, T.SUPPORT,
                             lambda m: support.append([m.trial_time, int(m.status)]),
                             qos_profile(T.SUPPORT))
    sub_status = node.create_subscription(DecompositionStatus, T.STATUS, statuses.append,
                                          qos_profile(T.STATUS))
    t0 = time.monotonic()
    while (pub.get_subscription_count() < 1 or node.count_publishers(T.SUPPORT) < 1
           or sub_status.get_publisher_count() < 1):
        if time.monotonic() - t0 > 60:
            print(json.dumps({"error": "decomposition node not found in 60 s"}), flush=True)
            return 3
        rclpy.spin_once(node, timeout_sec=0.05)
    time.sleep(0.5)  # the node's support publisher → our subscription, both ways matched
    msg = GaitState()
    for kind, fields in plan:
        pub.publish(M.fill_ros_msg(msg, fields))
        rclpy.spin_once(node, timeout_sec=0.004)
    n_good = sum(1 for k, _ in plan if k == "good")
    n_bad = len(plan) - n_good
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        rclpy.spin_once(node, timeout_sec=0.05)
        if (len(support) >= n_good and statuses and statuses[-1].states_rejected >= n_bad
                and statuses[-1].frames_published >= n_good):  # the 1 Hz status: final counts
            break
    for _ in range(10):  # anything late (more than expected would show here)
        rclpy.spin_once(node, timeout_sec=0.05)
    st = statuses[-1] if statuses else None
    result = {
        "plan": [[k, f["trial_time"]] for k, f in plan],
        "support": support,
        "status": None if st is None else {
            "states_received": st.states_received, "frames_published": st.frames_published,
            "states_rejected": st.states_rejected, "gaps": st.gaps, "last_error": st.last_error},
        "kinds": kinds,
    }
    Path(out_path).write_text(json.dumps(result))
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
