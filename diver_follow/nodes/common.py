"""Glue shared by the nodes: QoS profiles, the Jazzy main() idiom, diagnostics helpers."""

from __future__ import annotations

import collections
import signal
import sys
import threading
import time
from typing import Callable, Sequence

from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy,
                       qos_profile_sensor_data)

from diver_follow.params import ParamError
from diver_follow.stamps import sec_to_stamp

# Cameras and bags publish best effort: a reliable subscriber would hear nothing.
CAMERA_QOS = qos_profile_sensor_data
# Our own derived streams: reliable, shallow (a late consumer gets the newest, not a backlog).
STREAM_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
COMMAND_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)


def now_sec(node) -> float:
    t = node.get_clock().now().nanoseconds
    return t * 1e-9


def log_emitter(node):
    """``emit(level, text)`` on the node's logger, for ``loglimit.LogLimiter``. One call
    site per severity: rclpy refuses a call site whose severity changes between calls."""
    def emit(level: str, text: str) -> None:
        log = node.get_logger()
        if level == "error":
            log.error(text)
        elif level == "warning":
            log.warning(text)
        elif level == "debug":
            log.debug(text)
        else:
            log.info(text)
    return emit


def handle_guarded(node, handler: Callable, msg, what: str) -> None:
    """``handler(msg)`` with numpy's warnings sent to ``node.log`` (a ``LogLimiter``);
    any exception skips that one message: counted in ``node.callback_errors`` and logged
    (limited), so one message never takes the node down. After a stop (the context shut
    down) a failure is silent."""
    with node.log.warnings_to_log(node.get_name()):
        try:
            handler(msg)
        except Exception as exc:  # noqa: BLE001 - one message never takes the node down
            if not node.context.ok():
                return  # shutting down (a signal): the publishers' context is gone
            node.callback_errors += 1
            node.log.log("error", "unexpected", f"{what} message skipped "
                         f"({node.callback_errors} so far): unexpected error {exc!r}")


def header_at(stamp_sec: float, frame_id: str):
    from builtin_interfaces.msg import Time
    from std_msgs.msg import Header

    sec, nsec = sec_to_stamp(stamp_sec)
    return Header(stamp=Time(sec=sec, nanosec=nsec), frame_id=frame_id)


class RateMeter:
    """Counts events and reports their rate over the last report period (wall time)."""

    def __init__(self):
        self.count = 0
        self._last_count = 0
        self._last_t = time.monotonic()

    def tick(self, n: int = 1):
        self.count += n

    def rate(self) -> float:
        t = time.monotonic()
        dt = max(t - self._last_t, 1e-9)
        r = (self.count - self._last_count) / dt
        self._last_count, self._last_t = self.count, t
        return r


def diagnostic(node, name: str, level: int, message: str, values: dict):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    arr = DiagnosticArray()
    arr.header.stamp = node.get_clock().now().to_msg()
    st = DiagnosticStatus(level=level, name=f"{node.get_name()}: {name}", message=message,
                          hardware_id=node.get_name())
    st.values = [KeyValue(key=str(k), value=str(v)) for k, v in values.items()]
    arr.status = [st]
    return arr


def replace_timer(node, timer, rate_hz: float, callback):
    """A live rate change: the old timer is cancelled and destroyed, a new one returned."""
    timer.cancel()
    node.destroy_timer(timer)
    return node.create_timer(1.0 / rate_hz, callback)


EXECUTOR_ENV = "DIVER_FOLLOW_EXECUTOR"
EXECUTOR_KINDS = ("events", "single")
# the longest a node process waits before it looks at signals and the context again
SPIN_WAKE_S = 0.2


def make_executor(context=None, kind: str | None = None):
    """The executor a node process spins: rclpy's ``SingleThreadedExecutor`` by default,
    or with ``events`` its experimental C++ ``EventsExecutor`` where this rclpy has it
    (Jazzy >= 7.1.4; less CPU per wake-up, but rclpy 7.1.6's sometimes crashes the process
    on stop, and fails on callbacks that take (msg, message_info): opt-in only).

    ``kind`` (default: the ``DIVER_FOLLOW_EXECUTOR`` environment variable, else ``single``)
    is ``events`` or ``single``; anything else raises ValueError. Returns (executor, the
    kind actually used).
    """
    import os

    from rclpy.executors import SingleThreadedExecutor

    kind = (kind or os.environ.get(EXECUTOR_ENV, "") or "single").strip().lower()
    if kind not in EXECUTOR_KINDS:
        raise ValueError(f"{EXECUTOR_ENV}: {kind!r} is not one of {', '.join(EXECUTOR_KINDS)}")
    if kind == "events":
        try:
            from rclpy.experimental import EventsExecutor
        except ImportError:
            kind = "single"
        else:
            return EventsExecutor(context=context), "events"
    return SingleThreadedExecutor(context=context), kind


# glibc mallopt() parameters (malloc.h)
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
MALLOC_ENV = "DIVER_FOLLOW_MALLOC_TUNE"


def keep_large_buffers_mapped(mmap_threshold: int = 16 << 20,
                              trim_threshold: int = 256 << 20) -> bool:
    """Stop glibc from handing every large buffer back to the kernel.

    A camera frame (1.3 MB for 768x576 bgr8) passes through several buffers of its size
    per message (the DDS sample, the serialized message, the Python bytes/array). By
    default glibc serves each from a fresh ``mmap`` and unmaps it on free (or trims the
    heap top), so every message pays ~300 page faults per buffer and the kernel zeroing
    them. Measured here on one 768x576 bgr8 stream between two processes: the receiver's
    CPU per frame 3.3 -> 1.7 ms and publish -> callback 5.2 -> 2.4 ms (median). In the
    node pipeline the default behaviour is bimodal (it depends on where the buffers land
    in the heap, so some runs pay it and some do not); with this it does not. With a fixed
    mmap threshold above the frame size and a high trim threshold the buffers are reused
    from the heap. The price is that up to ``trim_threshold`` of freed memory per arena
    stays in the process. Off with ``DIVER_FOLLOW_MALLOC_TUNE=0``; a no-op (False) where
    there is no glibc ``mallopt``.
    """
    import ctypes
    import os

    if os.environ.get(MALLOC_ENV, "1").strip() == "0":
        return False
    try:
        libc = ctypes.CDLL(None)
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    ok = mallopt(_M_MMAP_THRESHOLD, int(mmap_threshold)) == 1
    return mallopt(_M_TRIM_THRESHOLD, int(trim_threshold)) == 1 and ok


def spin_until_shutdown(executor, stop: "threading.Event | None" = None) -> None:
    """Spin ``executor`` until ``stop`` is set (``StopSignals``: SIGINT/SIGTERM) or its
    context is shut down (rclpy.shutdown).

    spin_once in a loop, not spin(): the EventsExecutor's spin() waits in C++ and never
    returns to Python; ``StopSignals`` wakes the executor so the loop sees ``stop`` at once.

    A shutdown that lands between the context check and the wait-set build makes the
    SingleThreadedExecutor raise RCLError (a RuntimeError: "the given context is not valid,
    either rcl_init() was not called or rcl_shutdown() was called"), not
    ExternalShutdownException. With the context shut down that is the shutdown it says it
    is, and the loop ends; a RuntimeError while the context is still valid is a real fault
    and is re-raised.
    """
    while executor.context.ok() and not (stop is not None and stop.is_set()):
        try:
            executor.spin_once(timeout_sec=SPIN_WAKE_S)
        except RuntimeError:
            if executor.context.ok():
                raise
            return


STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def hold_stop_signals() -> None:
    """Block SIGINT/SIGTERM in this thread (and the threads it starts from now on): a
    stop that arrives stays pending until ``StopSignals`` takes it."""
    signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)


class StopSignals:
    """SIGINT/SIGTERM as an event, taken synchronously (``signal.sigwait``) by a thread of
    its own while the signals stay blocked in every other thread (``hold_stop_signals``).

    No handler ever runs inside other code: rclpy's own handlers (which shut the context
    down from their thread while callbacks and the detector's worker may still publish or
    take, and then raise KeyboardInterrupt wherever the main thread is) are not installed
    (``rclpy.init(signal_handler_options=NO)``); the stop is one flag that the spin loop
    checks, and ``attach(executor)`` makes a stop wake that executor at once. A signal
    that still reaches Python's own handler (a thread started before the signals were
    held does not block them) sets the same flag: Python handlers for both signals that do
    only that are installed when this is made in the main thread. ``signum`` is the first
    signal taken (None until then). Daemon thread: a process that ends without a signal
    leaves it waiting.
    """

    def __init__(self):
        self.event = threading.Event()
        self.signum: int | None = None
        self._lock = threading.Lock()
        self._executor = None
        if threading.current_thread() is threading.main_thread():
            for sig in STOP_SIGNALS:
                signal.signal(sig, self._on_python_signal)
        self._thread = threading.Thread(target=self._wait, name="stop-signals", daemon=True)
        self._thread.start()

    def _on_python_signal(self, signum, _frame) -> None:
        # between two bytecodes of the main thread, which may be inside the executor:
        # only the flag (the spin loop sees it within SPIN_WAKE_S)
        if self.signum is None:
            self.signum = signum
        self.event.set()

    def _wait(self) -> None:
        self._take(signal.sigwait(STOP_SIGNALS))

    def _take(self, signum: int) -> None:
        with self._lock:
            if self.signum is None:
                self.signum = signum
            self.event.set()
            if self._executor is not None:
                self._executor.wake()

    def is_set(self) -> bool:
        return self.event.is_set()

    def attach(self, executor) -> None:
        """Wake ``executor`` on a stop (at once, if the stop already came)."""
        with self._lock:
            self._executor = executor
            if self.event.is_set():
                executor.wake()

    def detach(self) -> None:
        """No more wake-ups (before the executor is shut down)."""
        with self._lock:
            self._executor = None


class LocalInput:
    """A node's input fed by another node of the same process instead of through DDS (the
    follower): ``deliver(msg, on_executor)`` runs ``handler(msg)`` at once when the caller
    is on the executor's thread, else queues the message (at most ``depth``, the oldest
    dropped and counted) and wakes the executor with a guard condition, so the handler
    always runs on the executor's thread, in order. An exception in the handler is logged
    on the receiving node and never reaches the sender."""

    def __init__(self, node, handler: Callable, depth: int = 5):
        self.node, self.handler = node, handler
        self._queue: collections.deque = collections.deque(maxlen=depth)
        self._lock = threading.Lock()
        self._gc = node.create_guard_condition(self._drain)
        self.delivered = 0
        self.dropped = 0

    def deliver(self, msg, on_executor: bool) -> None:
        if on_executor:
            self._run(msg)
            return
        with self._lock:
            if len(self._queue) == self._queue.maxlen:
                self.dropped += 1
            self._queue.append(msg)
        self._gc.trigger()

    def _drain(self) -> None:
        while True:
            with self._lock:
                if not self._queue:
                    return
                msg = self._queue.popleft()
            self._run(msg)

    def _run(self, msg) -> None:
        self.delivered += 1
        try:
            self.handler(msg)
        except Exception as exc:  # the receiver's failure, logged there; never the sender's
            if self.node.context.ok():
                self.node.get_logger().error(f"in-process input skipped: unexpected error "
                                             f"{exc!r}", throttle_duration_sec=2.0)


def take_directly(receiver, handler: Callable, sender) -> LocalInput:
    """Replace ``receiver``'s subscription (``receiver.sub``) by direct calls of
    ``handler`` with every message ``sender`` publishes (``sender.local_sinks``), through a
    ``LocalInput`` of ``receiver``, which is returned. Messages other processes publish on
    that topic no longer reach ``receiver``."""
    receiver.destroy_subscription(receiver.sub)
    receiver.sub = None
    inp = LocalInput(receiver, handler)
    sender.local_sinks.append(inp.deliver)
    return inp


def run_node(factory: Callable, args=None) -> int:
    """One node in its own process: ``run_nodes([factory], args)``."""
    return run_nodes([factory], args)


def run_nodes(factories: Sequence[Callable], args=None, ready: str | None = None,
              link: Callable | None = None) -> int:
    """The node process's main(): init, spin, an ordered clean stop on SIGINT/SIGTERM.

    Every node the ``factories`` build spins on one ``make_executor()`` in this process,
    the way a component container runs them (same names, topics and parameters as when
    each has a process of its own); ``ready`` is logged once all of them are up. A
    parameter error at start-up (e.g. a wrong-typed YAML value) or an unknown
    ``DIVER_FOLLOW_EXECUTOR`` is printed as one clear line, and the process exits with
    status 2 instead of a traceback. ``link(nodes)``, when given, runs once all of them
    exist, before the spin (the follower's in-process inputs).

    SIGINT/SIGTERM stay blocked in every thread (``hold_stop_signals``; the launchers in
    ``scripts/`` block them from their first line, before the imports, and every thread
    started later inherits that) and are taken by ``StopSignals``' thread; rclpy installs
    no signal handler of its own. A stop at any moment (during start-up it waits until the
    nodes exist) ends the spin, then, in this order: the nodes' own work is stopped, last
    node first (``stop_work()``, where a node has one: the servo's zeros, then the
    detector's thread joined), the nodes leave the executor, the
    executor shuts down, the nodes are destroyed, and only then is the context shut down.
    Nothing publishes, takes or logs on a shut-down context; exit status 0, no traceback.
    """
    import os

    hold_stop_signals()
    stop = StopSignals()
    import cv2
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions

    cv2.setNumThreads(int(os.environ.get("OPENCV_NUM_THREADS", "1")))
    keep_large_buffers_mapped()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    nodes = []
    executor = None
    code = 0
    try:
        try:
            executor, _ = make_executor()
        except ValueError as exc:
            raise ParamError(str(exc)) from None
        stop.attach(executor)
        for factory in factories:
            if stop.is_set():
                break
            nodes.append(factory())
            executor.add_node(nodes[-1])
        if link is not None and not stop.is_set():
            link(nodes)
        if ready and not stop.is_set():
            nodes[-1].get_logger().info(ready)
        spin_until_shutdown(executor, stop.event)
    except ExternalShutdownException:
        pass
    except ParamError as exc:
        print(f"[FATAL] parameter error: {exc}", file=sys.stderr)
        code = 2
    finally:
        stop.detach()
        for node in reversed(nodes):    # the servo (last) first: its zeros go out at once
            stop_work = getattr(node, "stop_work", None)
            if stop_work is not None:
                stop_work()
        if executor is not None:
            for node in nodes:
                try:
                    executor.remove_node(node)
                except Exception:  # a context shut down from outside (rclpy.shutdown)
                    pass
            executor.shutdown()
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
    return code
