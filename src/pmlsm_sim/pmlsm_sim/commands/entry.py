"""The ``pmlsm`` console command: ``pmlsm topic ...`` starts without loading the bench.

The bench's modules (the engine, numba's kernels, matplotlib) take seconds to import; the
topic tools need none of them, and a ``pmlsm topic hz`` that starts measuring seconds late
misses what it was started for.
"""
from __future__ import annotations

import signal
import sys
import threading


def interruptible() -> None:
    """Ctrl-C (SIGINT) and SIGTERM reach this process whatever it inherited: a process
    started with SIGINT ignored or blocked (both are inherited across exec, and Python keeps
    an ignored SIGINT ignored) would never stop on Ctrl-C. Seen 2026-12-18: a test suite run
    as a background job of a non-interactive shell (which POSIX shells start with SIGINT
    ignored) found every ``pmlsm launch`` it started deaf to its Ctrl-C."""
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    if signal.getsignal(signal.SIGTERM) is signal.SIG_IGN:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGTERM})


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if threading.current_thread() is threading.main_thread():
        interruptible()
    if argv[:1] == ['topic']:
        from pmlsm_msgs_py.cli.topic import main as topic_main  # deferred: each command loads only its own tools
        return topic_main(argv[1:], prog='pmlsm topic')
    if argv[:1] == ['lifecycle']:                # like ros2 lifecycle, without loading the bench
        # deferred: each command loads only its own tools
        from pmlsm_msgs_py.runtime.lifecycle import main as lifecycle_main
        return lifecycle_main(argv[1:])
    # deferred: the bench (numba, matplotlib: seconds), not for pmlsm topic
    from pmlsm_sim.commands.cli import main as bench_main
    return bench_main(argv)


if __name__ == '__main__':
    sys.exit(main())
