"""Boilerplate every gait_support node uses: environment, init, spin, shutdown without races.

``rclpy.spin`` with ``except KeyboardInterrupt`` exits 1 now and then on SIGINT/SIGTERM ("publisher's
context is invalid": rclpy's own signal handler shuts the context down while a callback still runs).
Here rclpy installs no signal handler; ours only sets a flag, the loop spins in short slices and
stops between callbacks, and then the node is destroyed and rclpy shut down in order. A signal is a
normal way to stop: exit code 0.

    def main(argv=None):
        return run_node(lambda args: MyNode(args), argv)

    if __name__ == "__main__":
        sys.exit(main())

A node may set ``self.finished = True`` to end the loop itself (e.g. a replay at the end of its
file) and ``self.exit_code`` to choose the exit code; ``on_shutdown()``, if it has one, runs after the
last callback and before the node is destroyed (close files there).
"""
from __future__ import annotations

import gc
import logging
import os
import signal
import sys
import threading
import time
import traceback
from typing import Callable, Sequence

from .. import rosenv
from .. import topics as T

log = logging.getLogger("gait_support.nodes")

SPIN_SLICE_S = 0.05  # longest wait for one spin_once: bounds the reaction time to a signal
# A node with a hot path (``hot_wait``) runs the executor only this often, without waiting: its
# timers, services and other subscriptions are served within this time (a spin_once costs
# ~0.2 ms even with nothing to do: 0.4 % of a core at this period, 2 % at 10 ms).
EXECUTOR_PERIOD_S = 0.05


class StopFlag:
    """Set by SIGINT/SIGTERM (or by hand); remembers the signal."""

    def __init__(self):
        self._ev = threading.Event()
        self.signum: int | None = None

    def set(self, signum: int | None = None):
        if self.signum is None:
            self.signum = signum
        self._ev.set()

    def is_set(self) -> bool:
        return self._ev.is_set()


class RateLimitedLog:
    """Warnings that cannot flood a log: each kind (``key``) is logged the first time at once,
    then at most every ``period_s`` with the count of that kind suppressed since. Kinds do not
    throttle each other (a flood of one kind of rejection must not hide another); past
    ``max_keys`` kinds the rest share one bucket, as do warnings without a key.

    Cheap when it does not log (a clock read): rclpy's own ``throttle_duration_sec`` inspects the
    caller's frame on every call (~1 ms), which at 1 kHz slows a node that drops states into
    dropping more.
    """

    _OTHER = object()  # the bucket of the kinds past max_keys

    def __init__(self, logger, period_s: float = 2.0, max_keys: int = 64):
        self.logger, self.period_s, self.max_keys = logger, period_s, max_keys
        self._last: dict = {}  # kind → when it was last logged
        self._suppressed: dict = {}  # kind → how many since

    def warning(self, text: str, key=None) -> bool:
        """Log ``text`` unless its kind was logged less than ``period_s`` ago; returns whether
        it was logged."""
        now = time.monotonic()
        if key not in self._last and len(self._last) >= self.max_keys:
            key = self._OTHER
        if now - self._last.get(key, -float("inf")) < self.period_s:
            self._suppressed[key] = self._suppressed.get(key, 0) + 1
            return False
        n = self._suppressed.pop(key, 0)
        self.logger.warning(text + (f" (and {n} more since)" if n else ""))
        self._last[key] = now
        return True


_RUNNING_KIND: str | None = None  # the executor of the node run_node is running


def executor_kind() -> str:
    """The executor of this process's node: the one run_node was told to use, else the env
    GAIT_SUPPORT_EXECUTOR, else "single"."""
    return _RUNNING_KIND or os.environ.get("GAIT_SUPPORT_EXECUTOR", "single")


def hot_path_supported() -> bool:
    """Whether run_node is running this process's node and drives its ``hot_wait`` (with the
    SingleThreadedExecutor; the EventsExecutor keeps its own count of ready messages, which
    taking them would confuse). A node spun by other code relies on its callbacks and timers."""
    return _RUNNING_KIND is not None and _RUNNING_KIND != "events"


def info_callbacks_supported() -> bool:
    """rclpy's EventsExecutor fails (SystemError) on callbacks that take MessageInfo."""
    return executor_kind() != "events"


def take_queued(sub, max_n: int):
    """(message, MessageInfo) of the messages already queued on ``sub``, at most ``max_n``.

    Lets a callback handle a burst in one executor wake-up: the SingleThreadedExecutor's wait set
    costs more than a frame at 1 kHz. (Only with that executor: the EventsExecutor keeps its own
    count of ready messages.)
    """
    for _ in range(max_n):
        try:
            with sub.handle:
                got = sub.handle.take_message(sub.msg_type, sub.raw)
        except Exception:  # noqa: BLE001 - shutting down: the executor takes over
            return
        if got is None:
            return
        yield got


class SubscriptionWaiter:
    """Wait for a few subscriptions directly, outside the executor: one rcl wait set, kept.

    rclpy's SingleThreadedExecutor rebuilds its wait set from every entity of the node (timers,
    parameter services, guard conditions) on each ``spin_once``: ~0.2 ms even when idle, a fifth
    of a frame at 1 kHz. A node's hot subscriptions are waited on here instead and drained with
    :func:`take_queued`; the executor still serves everything (these subscriptions too, should it
    find one ready) in short non-blocking spins (:func:`run_node`).
    """

    def __init__(self, node, subs):
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

        self.subs = list(subs)
        self._context = node.context
        self._ws = _rclpy.WaitSet(len(self.subs), 0, 0, 0, 0, 0, node.context.handle)

    def wait(self, timeout_s: float) -> list:
        """The subscriptions with something to take after at most ``timeout_s`` (maybe none)."""
        ws = self._ws
        handles = [self._context.handle] + [s.handle for s in self.subs]
        entered = []
        try:
            for h in handles:  # in use while waited on (not destroyed under the wait)
                h.__enter__()
                entered.append(h)
            ws.clear_entities()
            for s in self.subs:
                ws.add_subscription(s.handle)
            ws.wait(max(0, int(timeout_s * 1e9)))
            ready = ws.get_ready_entities("subscription")
            if not ready:
                return []
            return [s for s in self.subs if s.handle.pointer in ready]
        finally:
            for h in reversed(entered):
                h.__exit__(None, None, None)


def install_signal_handlers(flag: StopFlag, signals=(signal.SIGINT, signal.SIGTERM)) -> dict:
    """Make each signal set ``flag``; returns the previous handlers."""
    old = {}
    for s in signals:
        old[s] = signal.signal(s, lambda signum, frame: flag.set(signum))
    return old


def ensure_ros_environment() -> None:
    """Fill in the project's ROS variables this process lacks (loopback-only DDS by default).

    Variables already set win. Must run before ``rclpy.init``.
    """
    for k, v in rosenv.ros_environment().items():
        os.environ.setdefault(k, v)


def qos_profile(topic_or_qos):
    """An rclpy QoSProfile from a project topic name or a dict like gait_support.topics.QOS."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    q = T.qos_for(topic_or_qos) if isinstance(topic_or_qos, str) else dict(topic_or_qos)
    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL if q["history"] == "keep_all" else HistoryPolicy.KEEP_LAST,
        depth=int(q["depth"]),
        reliability=(ReliabilityPolicy.BEST_EFFORT if q["reliability"] == "best_effort"
                     else ReliabilityPolicy.RELIABLE),
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if q["durability"] == "transient_local"
                    else DurabilityPolicy.VOLATILE),
    )


def make_executor(kind: str = "single"):
    """``single``: rclpy SingleThreadedExecutor; ``events``: rclpy.experimental.EventsExecutor."""
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor()
    from rclpy.executors import SingleThreadedExecutor

    return SingleThreadedExecutor()


def _prog(args) -> str:
    name = os.path.basename(args[0]) if args else "node"
    if name.endswith(".py"):  # python -m gait_support.nodes.replay: argv[0] is the file
        name = "gait-support-" + name[:-3]
    return name


def _user_errors() -> tuple:
    """The exceptions that mean bad input (a file, a parameter), not a bug in the node."""
    from ..bag import BagError
    from ..errors import InputError

    return (InputError, BagError, FileNotFoundError, IsADirectoryError, PermissionError)


def run_node(node_factory: Callable[[list], object], args: Sequence[str] | None = None, *,
             executor: str | None = None, spin_slice_s: float = SPIN_SLICE_S) -> int:
    """Initialize rclpy, build the node, spin until a signal or ``node.finished``, shut down.

    ``node_factory(argv)`` gets the command line without ROS arguments and without the program
    name, and returns an rclpy Node. ``args``: the full command line (default ``sys.argv``).
    ``executor``: "single" (default) or "events" (env ``GAIT_SUPPORT_EXECUTOR`` otherwise).
    A node with a ``hot_wait(timeout_s)`` method (single executor only) does its own waiting for
    its hot work (states, a replay's next due time); the executor then spins without waiting
    every ``executor_period_s`` (default EXECUTOR_PERIOD_S) for the timers and services.
    Returns the exit code: 0 after a signal or a clean finish, ``node.exit_code`` if the node set
    one, 2 if rclpy could not start or building the node met bad input (an InputError or BagError,
    a missing file, ``SystemExit("message")``: one line on stderr, no traceback), 1 if building or
    spinning the node raised anything else (traceback).
    """
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    from rclpy.utilities import remove_ros_args

    global _RUNNING_KIND
    args = list(sys.argv if args is None else args)
    kind = executor or os.environ.get("GAIT_SUPPORT_EXECUTOR", "single")
    _RUNNING_KIND = kind
    flag = StopFlag()
    old = install_signal_handlers(flag)
    ensure_ros_environment()
    node = ex = None
    code = 0
    try:
        try:
            rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
        except Exception as e:
            print(f"{_prog(args)}: cannot start ROS 2: {e}", file=sys.stderr)
            return 2
        try:
            try:
                node = node_factory(remove_ros_args(args)[1:])
            except SystemExit as e:  # the node's own one-line refusal (a parameter, a file)
                if e.code is None or isinstance(e.code, int):
                    return int(e.code or 0)
                print(e.code, file=sys.stderr)
                return 2
            except _user_errors() as e:  # bad input: one line naming the file, no traceback
                print(f"{_prog(args)}: {e}", file=sys.stderr)
                return 2
            if flag.is_set():
                return 0
            # what the node built (model, imports: ~60 000 objects) is kept for good: frozen, a
            # full collection no longer scans it (65 ms under load, a stall of ~65 states at 1 kHz)
            gc.collect()
            gc.freeze()
            ex = make_executor(kind)
            ex.add_node(node)
            hot_wait = getattr(node, "hot_wait", None) if kind != "events" else None
            if hot_wait is None:
                while not flag.is_set() and not getattr(node, "finished", False):
                    ex.spin_once(timeout_sec=spin_slice_s)
            else:
                # the node's hot path waits itself (hot_wait(timeout_s)); the executor runs
                # the rest (timers, services, other subscriptions) every EXECUTOR_PERIOD_S
                period = float(getattr(node, "executor_period_s", EXECUTOR_PERIOD_S))
                next_ex = 0.0
                while not flag.is_set() and not getattr(node, "finished", False):
                    now = time.monotonic()
                    if now >= next_ex:
                        ex.spin_once(timeout_sec=0.0)
                        next_ex = time.monotonic() + period
                        if flag.is_set() or getattr(node, "finished", False):
                            break
                    hot_wait(min(max(0.0, next_ex - time.monotonic()), spin_slice_s))
            code = int(getattr(node, "exit_code", 0) or 0)
        except Exception:
            if flag.is_set():  # an error caused by the shutdown itself is not a failure
                log.debug("exception while stopping:\n%s", traceback.format_exc())
            else:
                traceback.print_exc()
                code = 1
        finally:
            if node is not None and hasattr(node, "on_shutdown"):
                try:
                    node.on_shutdown()
                except Exception:
                    traceback.print_exc()
                    code = code or 1
            if ex is not None:
                try:
                    ex.shutdown(timeout_sec=1.0)
                except Exception:
                    pass
            if node is not None:
                try:
                    node.destroy_node()
                except Exception:
                    pass
            rclpy.try_shutdown()
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    return code
