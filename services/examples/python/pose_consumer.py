#!/usr/bin/env python3
"""A plug-in consumer of the armpose pipeline's output, in Python.

Subscribes to ``<namespace>/pose`` and sleeps on the topic's event service (which the kinematics
stage notifies after each pose) until a pose arrives; prints one line per pose:

    pose seq 5 status converged joints 24 used 30 iterations 7 residual 0.3242 m latency 265.0 ms corrected [-0.3318, 1.2129, 0.7016, 1.4591, ...] bias [...] names [left_j1, left_j2, left_j3, left_j4, ...]

``names`` (the joints of the first angles) comes from the robot topic, once it has arrived.

``latency`` is the pose's age when it was received: now minus the frame's capture time (both
nanoseconds since the Unix epoch; the processes share the machine's clock).

    python3 pose_consumer.py [--namespace NS] [--count N] [--timeout S]

Exits 0 after N poses (``--count 0``: run until Ctrl-C), 1 when no pose arrived for S seconds,
2 when the topic cannot be opened (e.g. another message layout), 130 on Ctrl-C / SIGTERM.
"""

import argparse
import ctypes
import math
import os
import signal
import sys
import time

import armpose_messages as msg

# The longest single wait on the listener: bounds how late Ctrl-C / SIGTERM are handled.
WAIT_SLICE_S = 0.5

# The termination signals that arrived. The handler only records them: raising from a signal
# handler while the iceoryx2 library is inside a call confuses the binding, and a wait that a
# signal interrupts fails with ListenerWaitError(InterruptSignal), which the loop then handles.
stop_requests: list = []


def _stop(signum, _frame):
    stop_requests.append(signal.Signals(signum).name)


def pose_line(p: msg.Pose, now_ns: int, names=None) -> str:
    n = min(p.n_joints, msg.MAX_JOINTS)
    latency_ms = (now_ns - p.meta.published_at_source_ns()) / 1e6
    first = ", ".join(f"{a:.4f}" for a in p.corrected[: min(n, 4)])
    status = msg.POSE_STATUS.get(p.status, f"unknown({p.status})")
    bias = ", ".join(f"{b:.4f}" for b in p.bias[: min(n, 4)])
    return (
        f"pose seq {p.meta.seq} status {status} joints {n} used {p.used} "
        f"iterations {p.iterations} residual {p.residual_m:.4f} m "
        f"dense_rms {p.dense_rms_m * 1e3:.1f} mm "
        f"latency {latency_ms:.1f} ms corrected [{first}{', ...' if n > 4 else ''}] "
        f"bias [{bias}{', ...' if n > 4 else ''}]"
        + (f" names [{', '.join(names[: min(n, 4)])}{', ...' if n > 4 else ''}]" if names else "")
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--namespace",
        default=os.environ.get("ARMPOSE_NAMESPACE", msg.DEFAULT_NAMESPACE),
        help="the pipeline's namespace (services <namespace>/<topic>; default %(default)s)",
    )
    ap.add_argument(
        "--count", type=int, default=0, help="exit after this many poses (0: run until Ctrl-C)"
    )
    ap.add_argument(
        "--timeout",
        type=float,
        default=30.0,
        help="fail when no pose arrives for this many seconds (default %(default)s)",
    )
    args = ap.parse_args()
    if args.timeout <= 0:
        ap.error("--timeout must be positive")

    import iceoryx2 as iox2

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)

    service_name = msg.POSE.service_name(args.namespace)
    try:
        node = msg.create_node("armpose-py-pose-consumer")
        pose_service = msg.open_topic(node, args.namespace, msg.POSE, msg.Pose)
        subscriber = pose_service.subscriber_builder().buffer_size(msg.POSE.buffer).create()
        # The joints' names: the robot topic's last message (history), sent by the kinematics stage.
        robot_service = msg.open_topic(node, args.namespace, msg.ROBOT, msg.RobotInfo)
        robot_subscriber = robot_service.subscriber_builder().buffer_size(msg.ROBOT.buffer).create()
        listener = msg.open_event(node, args.namespace, msg.POSE).listener_builder().create()
    except Exception as e:  # iceoryx2 errors are plain exception classes
        if stop_requests:
            return 130
        print(
            f"error: cannot open {service_name} ({type(e).__name__}: {e}); was it created by "
            "another armpose version with other limits or message layouts?",
            file=sys.stderr,
        )
        return 2
    print(f"listening on {service_name}", file=sys.stderr, flush=True)

    received = 0
    names = None
    last_seq = None
    last_arrival = time.monotonic()
    while not stop_requests and (args.count == 0 or received < args.count):
        # Take every pose that is there (the history sample, or several since the last wake).
        while True:
            info = robot_subscriber.receive()
            if info is None:
                break
            robot = msg.RobotInfo()
            ctypes.memmove(ctypes.byref(robot), info.payload_ptr, ctypes.sizeof(robot))
            info.delete()
            names = robot.names()
        while args.count == 0 or received < args.count:
            sample = subscriber.receive()
            if sample is None:
                break
            pose = msg.Pose()
            ctypes.memmove(ctypes.byref(pose), sample.payload_ptr, ctypes.sizeof(pose))
            sample.delete()  # give the sample back at once: a subscriber may hold only a few
            now = time.time_ns()
            last_arrival = time.monotonic()
            if pose.meta.version != msg.FORMAT_VERSION:
                print(
                    f"skipping a pose of format version {pose.meta.version} "
                    f"(this consumer reads version {msg.FORMAT_VERSION})",
                    file=sys.stderr,
                )
                continue
            if last_seq is not None and pose.meta.seq <= last_seq:
                print(
                    f"sequence restarted at {pose.meta.seq} (was {last_seq})",
                    file=sys.stderr,
                )
            n = min(pose.n_joints, msg.MAX_JOINTS)
            if not all(math.isfinite(a) for a in pose.corrected[:n]):
                print(f"pose {pose.meta.seq} has non-finite angles", file=sys.stderr)
            last_seq = pose.meta.seq
            print(pose_line(pose, now, names), flush=True)
            received += 1
        if args.count and received >= args.count:
            break
        waited = time.monotonic() - last_arrival
        if waited >= args.timeout:
            print(
                f"error: timed out: no pose on {service_name} for {args.timeout:g} s "
                f"({received} received); is the pipeline running in namespace "
                f"{args.namespace!r}?",
                file=sys.stderr,
            )
            return 1
        # Sleep until the kinematics stage notifies (or the slice ends); no busy loop.
        remaining = min(args.timeout - waited, WAIT_SLICE_S)
        try:
            listener.timed_wait(iox2.Duration.from_secs_f64(max(remaining, 0.001)))
        except iox2.ListenerWaitError as e:
            # A signal interrupted the wait. Python runs the signal's handler only at the next
            # call or loop jump, so `stop_requests` is checked when the loop comes round again.
            if "InterruptSignal" not in str(e):
                raise
    if stop_requests:
        print(f"stopped by {stop_requests[0]} after {received} poses", file=sys.stderr)
        return 130
    print(f"received {received} poses", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
