"""The Foxglove layout shipped with the viewer (``pmlsm_sim/view/pmlsm.foxglove-layout.json``).

Import it in Foxglove (Layouts, Import from file) after connecting to ``ws://127.0.0.1:8765``.
Plots of the derived channels (:mod:`.derived`): positions against the plain reference (mm),
e_i (um), E_i (um) and E_i within +-10 um, the coupling gains, M_hat and B_hat beside the
nominal values; Raw Messages panels on the drive state and the faults topic. The shipped
file is for the axes ``axis1``-``axis3``; ``pmlsm view --write-layout FILE --axes ...``
writes one for other axes.
"""
from __future__ import annotations

import errno
import json
import os
import stat
from pathlib import Path

from pmlsm_msgs_py.contract import topics
from pmlsm_sim.view.derived import derived_topic

SHIPPED = Path(__file__).with_name('pmlsm.foxglove-layout.json')
DEFAULT_AXES = ('axis1', 'axis2', 'axis3')
WINDOW_S = 10.0          # the plots follow the newest 10 s


def _plot(title: str, series: list[tuple[str, str]], y_range: tuple[float, float] | None = None) -> dict:
    config = {'title': title, 'paths': [{'value': path, 'label': label, 'enabled': True,
                                         'timestampMethod': 'receiveTime'} for path, label in series],
              'showLegend': True, 'legendDisplay': 'floating', 'showXAxisLabels': True, 'showYAxisLabels': True,
              'isSynced': True, 'xAxisVal': 'timestamp', 'followingViewWidth': WINDOW_S}
    if y_range is not None:
        config['minYValue'], config['maxYValue'] = y_range
    return config


def _split(ids: list[str], direction: str) -> object:
    """A balanced tree of row / column splits over the panel ids."""
    if len(ids) == 1:
        return ids[0]
    half = len(ids) // 2
    other = 'column' if direction == 'row' else 'row'
    return {'first': _split(ids[:half], other), 'second': _split(ids[half:], other), 'direction': direction,
            'splitPercentage': 100.0 * half / len(ids)}


def layout(axes: tuple[str, ...] | list[str] = DEFAULT_AXES) -> dict:
    """The layout document for ``axes`` (Foxglove's exported-layout format)."""
    def each(field: str, suffix: str = '') -> list[tuple[str, str]]:
        return [(f'{derived_topic(a)}.{field}', f'{a}{suffix}') for a in axes]
    panels = {
        'Plot!positions': _plot('positions y_i and the plain reference r, mm',
                                [(f'{derived_topic(axes[0])}.r_mm', 'r'), *each('y_mm')]),
        'Plot!errors': _plot('e_i = r - y_i against the plain reference, um', each('e_um')),
        'Plot!synergistic': _plot('synergistic errors E_i, um', each('E_um')),
        'Plot!synergistic_detail': _plot('E_i within +-10 um', each('E_um'), (-10.0, 10.0)),
        'Plot!gains': _plot('coupling gains g_i', each('gain')),
        'Plot!mass': _plot('M_hat and the nominal M, kg', each('M_hat_kg') + each('M_nominal_kg', ' nominal')),
        'Plot!friction': _plot('B_hat and the nominal B, N*s/m',
                               each('B_hat_Nspm') + each('B_nominal_Nspm', ' nominal')),
        'RawMessages!state': {'topicPath': topics.DRIVE_STATE, 'diffEnabled': False, 'expansion': 'all'},
        'RawMessages!faults': {'topicPath': topics.FAULTS, 'diffEnabled': False, 'expansion': 'all'},
    }
    return {'configById': panels, 'globalVariables': {}, 'userNodes': {}, 'linkedGlobalVariables': [],
            'playbackConfig': {'speed': 1.0}, 'layout': _split(list(panels), 'row')}


def referenced_paths(document: dict) -> list[str]:
    """Every message path a layout's panels read (topic, or topic.field)."""
    out = []
    for config in document['configById'].values():
        out += [p['value'] for p in config.get('paths', [])]
        if 'topicPath' in config:
            out.append(config['topicPath'])
    return out


def write(path: Path, axes: tuple[str, ...] | list[str] = DEFAULT_AXES) -> None:
    """Write the layout for ``axes`` to ``path``, a regular file (made or replaced).

    :raises OSError: it cannot be written, or ``path`` is not a regular file (a FIFO would
        block the open until a reader came, a device takes anything).
    """
    text = (json.dumps(layout(axes), indent=2) + '\n').encode()
    path = Path(path)
    not_regular = OSError(errno.EINVAL, 'not a regular file; a layout is a JSON text file')
    if path.exists() and not path.is_file():
        raise not_regular
    # O_NONBLOCK: a FIFO made after the check is refused (ENXIO), never waited on.
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_NONBLOCK, 0o666)     # less the umask, as open() does
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise not_regular
        os.ftruncate(fd, 0)
        view = memoryview(text)
        while view:
            view = view[os.write(fd, view):]
    finally:
        os.close(fd)

