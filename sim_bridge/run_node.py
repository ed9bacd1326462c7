"""The ``main()`` every node of the package shares: init, spin, Ctrl-C, clean shutdown."""

from __future__ import annotations

import signal
import sys

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.signals import SignalHandlerOptions
from rvmtd_core.threads import limit_blas_threads


def run_node(prog, factory, args=None, *, until=None, on_exit=None):
    """Run the node ``factory()`` builds until Ctrl-C (or ``until(node)`` is true).

    Bad parameters (a ``ValueError`` or rclpy's ``ParameterException`` from the
    constructor) print one line naming them and give exit code 2; ``on_exit(node)`` runs
    before the node is destroyed, whatever ended it.
    :return: the process exit code.

    Ctrl-C (SIGINT) and SIGTERM set a flag that the spin loop checks, rather than raising
    ``KeyboardInterrupt`` wherever the signal lands (one landing while rclpy converts a
    message raises a ``RuntimeError`` from inside its bindings instead) or shutting the
    context down under a running callback (rclpy's own handlers: the callback's next
    publish fails). Either way the node would die without its shutdown save.

    The executor is rclpy's C++ ``EventsExecutor``: in lockstep every control period is a
    round trip through two nodes, and it takes a message to its callback in a fraction of
    the Python ``SingleThreadedExecutor``'s time (``bench/bench_train.py``).
    """
    limit_blas_threads()
    stop = []

    def request_stop(signum, frame):
        stop.append(signum)

    previous = {sig: signal.signal(sig, request_stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    code = 0
    try:
        node = factory()
        executor = EventsExecutor()
        executor.add_node(node)
        # spin_once in a loop, not spin(): the stop flag is checked between callbacks
        while not stop and rclpy.ok() and not (until is not None and until(node)):
            executor.spin_once(timeout_sec=0.1)
    except ExternalShutdownException:
        pass
    except (ValueError, ParameterException) as exc:
        print(f'{prog}: {exc}', file=sys.stderr)
        code = 2
    finally:
        if node is not None:
            if on_exit is not None:
                try:
                    on_exit(node)
                except OSError as exc:
                    print(f'{prog}: could not finish cleanly: {exc}', file=sys.stderr)
                    code = code or 1
            node.destroy_node()
        rclpy.try_shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return code
