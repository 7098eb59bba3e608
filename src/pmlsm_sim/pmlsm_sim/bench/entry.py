"""The ``pmlsm`` console command: ``pmlsm topic ...`` starts without loading the bench.

The bench's modules (the engine, numba's kernels, matplotlib) take seconds to import; the
topic tools need none of them, and a ``pmlsm topic hz`` that starts measuring seconds late
misses what it was started for.
"""
from __future__ import annotations

import sys


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ['topic']:
        from pmlsm_msgs_py.topic_cli import main as topic_main
        return topic_main(argv[1:], prog='pmlsm topic')
    from .cli import main as bench_main
    return bench_main(argv)


if __name__ == '__main__':
    sys.exit(main())
