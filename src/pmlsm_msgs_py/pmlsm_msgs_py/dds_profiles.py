"""The Fast DDS profiles file of each process of the graph, and the one rule for choosing it.

Loopback UDP, never shared memory, on one host. Under ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``
(how every process of the project runs) rmw_fastrtps gives each participant Fast DDS's
shared-memory transport beside UDP, whatever ``FASTDDS_BUILTIN_TRANSPORTS`` says. A
shared-memory port is a ring buffer in ``/dev/shm`` guarded by one mutex that the writing
process (``try_push``) and the reading process (its listener thread) both take; a process
killed while it holds it leaves it held, and every later write to that port waits for good.
Seen in a fresh clone's CI run on 2026-12-25: after the fault suite's SIGKILL of the
coordinator, the sim's state publish stood in rclpy's ``publish`` for the 90 s until the
launcher gave up (its stack is in the run's log); a probe of the day before had seen such a
write held 1.000 s. A UDP write never waits for another process: a dead reader's datagrams
are dropped. So on one host each process's profile gives its participant one default
unicast locator, UDPv4 on 127.0.0.1: its readers receive over loopback UDP only, and the
graph's writers, which send to the locators a reader announces, reach them so.

Every process that imports the package gets the plain graph profile unless a profiles file
is already given (:func:`default_to_graph`, from the package's ``__init__``, which every
entry point imports before ``rclpy.init``). A process with a role of its own takes that
role's file, with the same locator added (:func:`use`, :func:`with_profile`): the composed
process (:data:`COMPOSED`), the recorder (:data:`RECORDER`), writers that an outside
recorder records (:data:`RECORDED_WRITERS`). The files with the locator are written once
per content to a directory of the user's own under the temporary directory. Under any other
discovery range (across hosts, :mod:`pmlsm_sim.bench.hosts`) a process gets its role's file
as shipped (or none), because a loopback locator would cut it off from the other host;
there ``FASTDDS_BUILTIN_TRANSPORTS=UDPv4`` keeps shared memory out, which rmw honours there.

A profiles file of the user's own always wins: then the user decides the transport. A
reader outside the graph that offers shared memory (a plain ``ros2 topic echo`` run without
these profiles) is still written to through it (doc/known-gaps.md).

Pure standard library, no rclpy: the engine's Dask workers import the package too.
"""
from __future__ import annotations

import hashlib
import os
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Mapping, MutableMapping
from pathlib import Path

__all__ = ['COMPOSED', 'LOOPBACK', 'RECORDED_WRITERS', 'RECORDER', 'ROLES', 'VARIABLES', 'default_to_graph',
           'given', 'loopback_only', 'ours', 'profile_for', 'use', 'users_own', 'with_profile']

_HERE = Path(__file__).parent
#: The composed process: its readers do not match its own writers.
COMPOSED = _HERE / 'composed_profile.xml'
#: The recorder: its readers keep every sample until taken.
RECORDER = _HERE / 'recorder_profile.xml'
#: The graph's writers while an outside recorder records them: a heartbeat every 10 ms.
RECORDED_WRITERS = _HERE / 'recorded_writer_profile.xml'
#: The roles with a profiles file of their own, as shipped.
ROLES = (COMPOSED, RECORDER, RECORDED_WRITERS)
#: The environment variables through which Fast DDS finds a profiles file (either name;
#: the Fast DDS 2.14 of Jazzy reads the first).
VARIABLES = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')
#: The one unicast locator of a participant on one host.
LOOPBACK = '127.0.0.1'
_RANGE = 'ROS_AUTOMATIC_DISCOVERY_RANGE'
_NS = 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'
_EMPTY = f'<dds xmlns="{_NS}"><profiles/></dds>'


def given(env: Mapping[str, str]) -> set[str]:
    """The profiles files ``env`` gives Fast DDS (empty values ignored)."""
    return {env[v] for v in VARIABLES if env.get(v)}


def loopback_only(env: Mapping[str, str]) -> bool:
    """Whether ``env``'s discovery range keeps the graph on this host (``LOCALHOST``)."""
    return env.get(_RANGE, '').strip().upper() == 'LOCALHOST'


def _generated_dir() -> Path:
    """This user's directory of the files with the loopback locator (mode 0700; a fresh one
    where the usual name is taken by someone else)."""
    path = Path(tempfile.gettempdir()) / f'pmlsm-dds-profiles-{os.getuid()}'
    try:
        path.mkdir(mode=0o700, exist_ok=True)
        info = path.lstat()
        if path.is_symlink() or info.st_uid != os.getuid() or info.st_mode & 0o077:
            raise PermissionError(path)
    except OSError:
        path = Path(tempfile.mkdtemp(prefix='pmlsm-dds-profiles-'))
    return path


def ours(path: str) -> bool:
    """Whether ``path`` is one of the project's profiles files (shipped or generated)."""
    p = Path(path)
    return p in ROLES or p.name.startswith('pmlsm-loopback-')


def users_own(env: Mapping[str, str]) -> bool:
    """Whether ``env`` gives Fast DDS a profiles file that is not one of the project's."""
    return any(not ours(p) for p in given(env))


def _with_loopback(text: str) -> str:
    """A profiles file's text with the loopback locator as its participant's default
    unicast locator list (a default participant profile added where it has none)."""
    ET.register_namespace('', _NS)
    root = ET.fromstring(text)
    profiles = root.find(f'{{{_NS}}}profiles')
    if profiles is None:
        profiles = ET.SubElement(root, f'{{{_NS}}}profiles')
    participant = next((p for p in profiles.findall(f'{{{_NS}}}participant')
                        if p.get('is_default_profile') == 'true'), None)
    if participant is None:
        participant = ET.Element(f'{{{_NS}}}participant',
                                 {'profile_name': 'pmlsm_graph_participant', 'is_default_profile': 'true'})
        profiles.insert(0, participant)
    rtps = participant.find(f'{{{_NS}}}rtps')
    if rtps is None:
        rtps = ET.SubElement(participant, f'{{{_NS}}}rtps')
    for old in rtps.findall(f'{{{_NS}}}defaultUnicastLocatorList'):
        rtps.remove(old)
    locators = ET.Element(f'{{{_NS}}}defaultUnicastLocatorList')
    address = ET.SubElement(ET.SubElement(ET.SubElement(locators, f'{{{_NS}}}locator'), f'{{{_NS}}}udpv4'),
                            f'{{{_NS}}}address')
    address.text = LOOPBACK
    rtps.insert(0, locators)
    return '<?xml version="1.0" encoding="UTF-8" ?>\n' + ET.tostring(root, encoding='unicode') + '\n'


def profile_for(role: Path | None, env: Mapping[str, str]) -> Path | None:
    """The profiles file of a process of ``role`` (None: a plain graph process) under
    ``env``'s discovery range: on one host the role's file with the loopback locator
    (written if not there yet), else the role's file as shipped (None for a plain one)."""
    if not loopback_only(env):
        return role
    text = _with_loopback(role.read_text() if role is not None else _EMPTY)
    name = 'graph' if role is None else role.stem
    path = _generated_dir() / f'pmlsm-loopback-{name}-{hashlib.sha256(text.encode()).hexdigest()[:12]}.xml'
    if not path.exists():
        partial = path.with_suffix(f'.{os.getpid()}.part')
        partial.write_text(text)
        os.replace(partial, path)         # a reader never sees a half-written file
    return path


def use(role: Path | None, env: MutableMapping[str, str] = os.environ) -> bool:
    """Give ``env`` (this process's environment by default; call it before ``rclpy.init``:
    Fast DDS reads the file when the process's first participant is made) the profiles file
    of ``role`` (:func:`profile_for`). Returns whether the project's file is in use (False:
    the user's own stays)."""
    if users_own(env):
        return False
    path = profile_for(role, env)
    for variable in VARIABLES:
        if path is None:
            env.pop(variable, None)
        else:
            env[variable] = str(path)
    return path is not None


def with_profile(env: Mapping[str, str], role: Path | None = None) -> dict[str, str]:
    """A copy of ``env`` with the profiles file of ``role`` for ``env``'s discovery range
    (:func:`use`); ``env`` as it is where the user gives a file of their own."""
    out = dict(env)
    use(role, out)
    return out


def default_to_graph(env: MutableMapping[str, str] = os.environ) -> None:
    """The plain graph profile, unless a profiles file is given already (the user's, or one
    of ours that a launcher chose for this process)."""
    if not given(env):
        use(None, env)
