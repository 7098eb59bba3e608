"""The viewer's command-line options (``pmlsm view``, the ``viewer`` executable), apart from
the viewer itself so that building the ``pmlsm`` parser imports neither rclpy nor foxglove."""
from __future__ import annotations

from pmlsm_sim.view.tap import DEFAULT_HOST, DEFAULT_PORT, DEFAULT_RATE_HZ

#: The viewer's rates, messages per topic and second (besides 0: every message): one every
#: 1000 s at the least, and above the graph's 1 kHz nothing is left to drop.
MIN_RATE_HZ, MAX_RATE_HZ = 1e-3, 1e6


def add_arguments(parser) -> None:
    """The viewer's options (``pmlsm view`` and the ``viewer`` executable)."""
    parser.add_argument('--host', default=DEFAULT_HOST, help='address to listen on (default %(default)s: this '
                        'machine only)')
    parser.add_argument('--port', type=int, default=DEFAULT_PORT, help='WebSocket port (default %(default)s; 0: '
                        'any free one)')
    rate = parser.add_mutually_exclusive_group()
    rate.add_argument('--rate', type=float, default=DEFAULT_RATE_HZ, metavar='HZ',
                      help='messages per topic and second sent to Foxglove (default %(default)g)')
    rate.add_argument('--full-rate', dest='rate', action='store_const', const=0.0, help='every message')
    parser.add_argument('--duration', type=float, default=None, metavar='S', help='stop after S seconds')
    parser.add_argument('--write-layout', metavar='FILE', help='write the Foxglove layout for --axes to FILE and '
                        'exit (the one installed, pmlsm_sim/view/pmlsm.foxglove-layout.json, is for axis1-axis3)')
    parser.add_argument('--axes', nargs='+', metavar='AXIS', default=['axis1', 'axis2', 'axis3'],
                        help='with --write-layout: the axis names (default %(default)s)')


def view_problem(port: int, rate_hz: float, prefix: str = '--') -> str | None:
    """What is wrong with a viewer's port and rate (the options named with ``prefix``), or None."""
    if not 0 <= port <= 65535:
        return f'{prefix}port {port}: allowed 0-65535'
    if not (rate_hz == 0 or MIN_RATE_HZ <= rate_hz <= MAX_RATE_HZ):
        return (f'{prefix}rate {rate_hz}: 0 (every message) or {MIN_RATE_HZ:g}-{MAX_RATE_HZ:g} messages per topic '
                'and second')
    return None


def check_arguments(parser, args) -> None:
    problem = view_problem(args.port, args.rate)
    if problem:
        parser.error(problem)
    if args.duration is not None and not args.duration > 0:
        parser.error(f'--duration {args.duration}: a time > 0 s')
