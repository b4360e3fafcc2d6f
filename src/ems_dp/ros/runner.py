"""One way to run every ems_dp node process: init, construct, spin, shut down cleanly.

SIGINT and SIGTERM end the spin loop (a launcher stops nodes with either). Then the node drains: its
publishers wait until every subscriber has acknowledged what they sent (Fast DDS publishes
asynchronously: a process that exits at once takes its last messages with it), and a node that counts
what it takes in (the recorder's `received_count()`) spins until that count has been still for QUIET s. Its
optional close() then runs (the recorder closes its bag, the simulator stops its drive thread) before it
is destroyed.
Bad configuration, whether the node's own check (EmsDpError) or rclpy's range and type checks of a
parameter, ends the process with one line on stderr and exit status 2, never a traceback.

Executor: rclpy's events executor (C++, `rclpy.experimental`) where this rclpy has it, else the
SingleThreadedExecutor; EMS_DP_EXECUTOR=single|events chooses. Both run every callback on one thread.
The events executor takes a message and calls its callback from C++, where the SingleThreadedExecutor
rebuilds a wait set in Python for each: in the closed loop at 200 steps/s it halves the processes' CPU
time (planner 9.7 -> 4.5 s, recorder 8.3 -> 2.5 s over the 5905 s drive), time the planner's solve
thread gets back. It has no guard conditions: no node here uses one (the planner hands a finished
solve back as an executor task).
"""
from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal
import sys
import time
from typing import Callable

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

from ems_dp.errors import EmsDpError

EXIT_OK, EXIT_FAILED, EXIT_BAD_CONFIG = 0, 1, 2
# s, the most a stopping node waits for its subscribers to acknowledge: a recorder that resumes after a
# stall gets its backlog by DDS repair, paced by the writer's heartbeats; with 5 s the simulator once (of
# four full runs here) exited before a recorder frozen for the whole drive had caught up, and the bag
# lost what it had not yet received
ACK_TIMEOUT = 20.0
# s without a new message: a draining node has taken what was sent to it (0.3 s lost the last /clock of an
# unthrottled 5905 s drive once, with both cores busy with another process besides the loop)
QUIET = 1.0
DRAIN_MAX = 10.0        # s, the most a node drains
MMAP_THRESHOLD = 256 * 1024     # bytes: larger blocks are mapped on their own and go back to the OS when freed
EXECUTORS = ("events", "single")


def make_executor(kind: str | None = None):
    """The executor a node process spins: kind "events" (rclpy's events executor, where available) or
    "single" (SingleThreadedExecutor); None: $EMS_DP_EXECUTOR, default "events"."""
    kind = kind if kind is not None else os.environ.get("EMS_DP_EXECUTOR", "events")
    if kind not in EXECUTORS:
        raise EmsDpError(f"EMS_DP_EXECUTOR must be one of {', '.join(EXECUTORS)}, got {kind!r}")
    if kind == "events":
        try:
            from rclpy.experimental import EventsExecutor
        except ImportError:         # an rclpy without it (before Jazzy's 7.1)
            return SingleThreadedExecutor()
        return EventsExecutor()
    return SingleThreadedExecutor()


def fix_mmap_threshold(nbytes: int = MMAP_THRESHOLD) -> bool:
    """Keep glibc from raising its mmap threshold as arrays are freed (it does, up to 32 MB): otherwise a
    solve's per-trip arrays (MBs each, allocated on the solver thread) are recycled through per-thread
    heaps that never shrink, and a planner's RSS creeps up by tens of MB over a few long trips. Returns
    whether it applied (glibc only)."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        return bool(libc.mallopt(-3, int(nbytes)))       # M_MMAP_THRESHOLD
    except (OSError, AttributeError):
        return False


def wait_acked(node, timeout: float = ACK_TIMEOUT) -> bool:
    """Wait (spinning nothing) until every reliable publisher of `node` has its messages acknowledged by
    all matched subscribers, at most `timeout` s in all; whether they all were."""
    from rclpy.duration import Duration
    end = time.monotonic() + timeout
    ok = True
    for pub in list(node.publishers):
        left = max(end - time.monotonic(), 0.0)
        ok = pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))) and ok
    return ok


def drain(executor, received: Callable[[], int], quiet: float = QUIET, longest: float = DRAIN_MAX) -> None:
    """Spin until `received()` has not changed for `quiet` s (at most `longest` s)."""
    end = time.monotonic() + longest
    last, still = received(), time.monotonic()
    while rclpy.ok() and time.monotonic() < end and time.monotonic() - still < quiet:
        executor.spin_once(timeout_sec=0.05)
        n = received()
        if n != last:
            last, still = n, time.monotonic()


def run_node(factory: Callable, name: str, args=None, *, start: Callable | None = None,
             done: Callable | None = None) -> int:
    """Run the node `factory()` until `done(node)`, a signal or an external shutdown; returns the exit status.

    start(node): called once the node exists (e.g. a lifecycle autostart); a non-zero int it returns
    becomes the exit status without spinning. At the end the node drains (see the module doc).
    """
    fix_mmap_threshold()
    rclpy.init(args=args if args is not None else sys.argv, signal_handler_options=SignalHandlerOptions.NO)
    stop = []

    def on_signal(signum, frame):
        stop.append(signum)

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    node = None
    executor = None
    try:
        executor = make_executor()      # first: a bad EMS_DP_EXECUTOR ends the process before it publishes
        node = factory()
        rc = start(node) if start else None
        if rc:
            return int(rc)
        executor.add_node(node)
        while not stop and rclpy.ok() and not (done and done(node)):
            executor.spin_once(timeout_sec=0.1)
        received = getattr(node, "received_count", None)
        if received is not None:
            drain(executor, received)
        if not wait_acked(node):
            print(f"{name}: some subscriber did not acknowledge the last messages within {ACK_TIMEOUT} s",
                  file=sys.stderr, flush=True)
        return int(getattr(node, "exit_status", EXIT_OK))     # (a node whose own work failed sets it)
    except (EmsDpError, ParameterException) as exc:
        print(f"{name}: error: {exc}", file=sys.stderr, flush=True)
        return EXIT_BAD_CONFIG
    except (KeyboardInterrupt, ExternalShutdownException):
        return EXIT_OK
    finally:
        if node is not None:
            close = getattr(node, "close", None)
            if close is not None:
                close()
            if executor is not None:
                executor.remove_node(node)
            node.destroy_node()
        rclpy.try_shutdown()
        for s, h in old.items():
            signal.signal(s, h)
