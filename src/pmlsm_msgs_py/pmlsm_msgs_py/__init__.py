"""The contract of the PMLSM bench: topic names, QoS profiles, typed views of messages.

Every topic uses a common_interfaces type so any ROS tool can show it; :mod:`.views` says
what each field means, in SI units, and converts to and from the messages.

One BLAS thread. numpy and scipy ship OpenBLAS, which by default runs a worker thread per
CPU and hands it work even for a 7x7 matrix: on a busy machine the caller then waits for
the worker to get a CPU, a scheduler slice. On this 2-core machine, loaded (load average
5.9), scipy's ``expm`` of a 7x7 matrix took 7.9-8.0 ms under the default threads and
22-27 us under one (``python tools/benchmark.py --blas``, 8 fresh processes each,
2026-12-24); the plant computes one per axis at start and at a mass change, the observer
one per sample interval. Every matrix here is tiny, so importing any of the five packages (each
imports this one first) asks OpenBLAS for one thread: ``OPENBLAS_NUM_THREADS=1`` before
numpy loads it, unless the user set the variable, and :func:`.blas.limit` where numpy was
loaded before (:mod:`.blas`).

Loopback UDP, not shared memory, between the graph's processes: importing any of the five
packages gives this process's Fast DDS the graph's profiles file (:mod:`.dds_profiles`:
its readers receive over 127.0.0.1 UDP only, because a process killed at the wrong moment
can leave a shared-memory port locked and every later write to it waiting for good),
unless a profiles file is already given. It must come before the process's first
participant (``rclpy.init``), as every entry point of the project does by importing it.
"""
import os as _os
import sys as _sys

from pmlsm_msgs_py.core.dds_profiles import default_to_graph as _default_to_graph

_default_to_graph()

_os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
if 'numpy' in _sys.modules and _os.environ['OPENBLAS_NUM_THREADS'] == '1':     # loaded before us
    from pmlsm_msgs_py.core.blas import limit as _limit
    _limit(1)
