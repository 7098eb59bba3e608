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

Every process started by ``pmlsm launch`` gets it (:func:`pmlsm_sim.commands.launch.ros_environment`),
and so does every process that imports the package with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``
in its environment, unless a profiles file is given already (:func:`default_to_graph`, from
the package's ``__init__``, which every entry point imports before ``rclpy.init``; an entry
point that sets the range itself calls it again). A process with roles of its own adds each
role's file to what it has (:func:`use`): the composed process (:data:`COMPOSED`), the
recorder (:data:`RECORDER`), writers that an outside recorder records
(:data:`RECORDED_WRITERS`); a composed process recorded from outside keeps both. The files
so made are written once per content to a directory of the user's own under the temporary
directory. Where the graph is not on one host (another discovery range, or a static peer
that is not a loopback address) no loopback locator is added, because it would cut the
process off from the other host; across hosts (:mod:`pmlsm_sim.commands.hosts`)
``FASTDDS_BUILTIN_TRANSPORTS=UDPv4`` keeps shared memory out, which rmw honours there.

A profiles file of the user's own always wins: then the user decides the transport (one given
only as ``FASTDDS_DEFAULT_PROFILES_FILE`` is copied to the name Fast DDS 2.14 reads). A
reader outside the graph that offers shared memory (a plain ``ros2 topic echo`` run without
these profiles) is still written to through it (doc/known-gaps.md).

Pure standard library, no rclpy: the engine's Dask workers import the package too.
"""
from __future__ import annotations

import functools
import hashlib
import ipaddress
import os
import sys
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Mapping, MutableMapping
from pathlib import Path

__all__ = ['COMPOSED', 'LOOPBACK', 'RECORDED_WRITERS', 'RECORDER', 'ROLES', 'VARIABLES', 'default_to_graph',
           'given', 'loopback_only', 'on_this_host', 'ours', 'profile_for', 'use', 'users_own', 'with_profile']

_HERE = Path(__file__).parent
#: The composed process: its readers do not match its own writers.
COMPOSED = _HERE / 'composed_profile.xml'
#: The recorder: its readers keep every sample until taken.
RECORDER = _HERE / 'recorder_profile.xml'
#: The graph's writers while an outside recorder records them: a heartbeat every 10 ms.
RECORDED_WRITERS = _HERE / 'recorded_writer_profile.xml'
#: The roles with a profiles file of their own, as shipped.
ROLES = (COMPOSED, RECORDER, RECORDED_WRITERS)
#: The environment variables through which Fast DDS finds a profiles file (the Fast DDS 2.14
#: of Jazzy reads the first only; Fast DDS 3 the second).
VARIABLES = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')
#: The one unicast locator of a participant on one host.
LOOPBACK = '127.0.0.1'
_RANGE = 'ROS_AUTOMATIC_DISCOVERY_RANGE'
_PEERS = 'ROS_STATIC_PEERS'
_PREFIX = 'pmlsm-profile-'           # the files made here
_NS = 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'
_EMPTY = f'<dds xmlns="{_NS}"><profiles/></dds>'


def _tag(name: str) -> str:
    return f'{{{_NS}}}{name}'


def given(env: Mapping[str, str]) -> set[str]:
    """The profiles files ``env`` gives Fast DDS (empty values ignored)."""
    return {env[v] for v in VARIABLES if env.get(v)}


def _loopback_peer(peer: str) -> bool:
    if peer.strip().lower() == 'localhost':
        return True
    try:
        return ipaddress.ip_address(peer.strip()).is_loopback
    except ValueError:
        return False


def loopback_only(env: Mapping[str, str]) -> bool:
    """Whether ``env`` keeps the graph on this host: discovery range ``LOCALHOST`` and no
    static peer (``ROS_STATIC_PEERS``, which rmw adds under that range too) off it."""
    peers = [p for p in env.get(_PEERS, '').split(';') if p.strip()]
    return env.get(_RANGE, '').strip().upper() == 'LOCALHOST' and all(_loopback_peer(p) for p in peers)


@functools.cache
def _generated_dir() -> Path:
    """This user's directory of the files made here (mode 0700; once per process a fresh one,
    with a warning, where the usual name is someone else's or open to others)."""
    path = Path(tempfile.gettempdir()) / f'pmlsm-dds-profiles-{os.getuid()}'
    try:
        path.mkdir(mode=0o700, exist_ok=True)
        info = path.lstat()
        if path.is_symlink() or info.st_uid != os.getuid() or info.st_mode & 0o077:
            raise PermissionError(f'{path}: not a directory of this user\'s alone')
    except OSError as exc:
        path = Path(tempfile.mkdtemp(prefix='pmlsm-dds-profiles-'))
        print(f'pmlsm: {exc}; the Fast DDS profiles go to {path}', file=sys.stderr)
    return path


def ours(path: str) -> bool:
    """Whether ``path`` is one of the project's profiles files (shipped or made here)."""
    p = Path(path)
    return p in ROLES or p.name.startswith(_PREFIX)


def users_own(env: Mapping[str, str]) -> bool:
    """Whether ``env`` gives Fast DDS a profiles file that is not one of the project's."""
    return any(not ours(p) for p in given(env))


def _merged(base: Path | None, role: Path | None) -> ET.Element:
    """The profiles of ``base`` (one of ours, or none) with ``role``'s default profiles in
    place of those of the same kind (participant, data_writer, data_reader)."""
    ET.register_namespace('', _NS)
    root = ET.fromstring(base.read_text() if base is not None else _EMPTY)
    profiles = root.find(_tag('profiles'))
    if profiles is None:
        profiles = ET.SubElement(root, _tag('profiles'))
    shipped = ET.fromstring(role.read_text()).find(_tag('profiles')) if role is not None else None
    if shipped is not None:
        for element in list(shipped):
            if element.get('is_default_profile') == 'true':
                for old in [e for e in profiles if e.tag == element.tag and e.get('is_default_profile') == 'true']:
                    profiles.remove(old)
            profiles.append(element)
    return root


def _set_loopback(root: ET.Element, on: bool) -> None:
    """The default participant's default unicast locators: the loopback one only (``on``),
    or none of ours (the participant's own default)."""
    profiles = root.find(_tag('profiles'))
    assert profiles is not None
    participant = next((p for p in profiles.findall(_tag('participant'))
                        if p.get('is_default_profile') == 'true'), None)
    if participant is None:
        if not on:
            return
        participant = ET.Element(_tag('participant'),
                                 {'profile_name': 'pmlsm_graph_participant', 'is_default_profile': 'true'})
        profiles.insert(0, participant)
    rtps = participant.find(_tag('rtps'))
    if rtps is None:
        rtps = ET.SubElement(participant, _tag('rtps'))
    for old in rtps.findall(_tag('defaultUnicastLocatorList')):
        rtps.remove(old)
    if on:
        locators = ET.Element(_tag('defaultUnicastLocatorList'))
        udp = ET.SubElement(ET.SubElement(locators, _tag('locator')), _tag('udpv4'))
        ET.SubElement(udp, _tag('address')).text = LOOPBACK
        rtps.insert(0, locators)


def profile_for(role: Path | None, env: Mapping[str, str], base: Path | None = None) -> Path | None:
    """The profiles file of a process of ``role`` (None: a plain graph process) that has
    ``base`` (one of ours) already, under ``env``: with the loopback locator where the graph
    is on one host (:func:`loopback_only`). Off one host and with no ``base``: the role's
    file as shipped (None for a plain one). A file made here is written once per content
    (and its content worked out once per process for each role, base and range)."""
    on = loopback_only(env)
    if base is None and not on:
        return role
    name, text = _made(role, base, on)
    path = _generated_dir() / name
    if not path.exists():
        partial = path.with_suffix(f'.{os.getpid()}.part')
        partial.write_text(text)
        os.replace(partial, path)         # a reader never sees a half-written file
    return path


@functools.lru_cache(maxsize=32)
def _made(role: Path | None, base: Path | None, on: bool) -> tuple[str, str]:
    """The name and text of the file :func:`profile_for` makes (a base of ours is named by
    its content, or shipped, so the same name always holds the same profiles)."""
    root = _merged(base, role)
    _set_loopback(root, on)
    text = '<?xml version="1.0" encoding="UTF-8" ?>\n' + ET.tostring(root, encoding='unicode') + '\n'
    return f'{_PREFIX}{hashlib.sha256(text.encode()).hexdigest()[:16]}.xml', text


def use(role: Path | None, env: MutableMapping[str, str] = os.environ, keep: bool = True) -> bool:
    """Give ``env`` (this process's environment by default; call it before ``rclpy.init``:
    Fast DDS reads the file when the process's first participant is made) the profiles file
    of ``role`` (:func:`profile_for`), on top of the roles of the file of ours it has
    (``keep``; else from none). Returns whether a file of the project's is in use (False:
    the user's own stays, or the file could not be written: a warning says so)."""
    if users_own(env):
        lone = [env[v] for v in VARIABLES if env.get(v)]
        if len(lone) == 1:                # one name given: Fast DDS 2.14 reads only the first
            for variable in VARIABLES:
                env[variable] = lone[0]
        return False
    current = next(iter(given(env)), None) if keep else None
    base = Path(current) if current is not None and Path(current).is_file() else None
    try:
        path = profile_for(role, env, base)
    except (OSError, ET.ParseError) as exc:
        print(f'pmlsm: no Fast DDS profile for this process ({exc}); it may use shared memory', file=sys.stderr)
        return False
    for variable in VARIABLES:
        if path is None:
            env.pop(variable, None)
        else:
            env[variable] = str(path)
    return path is not None


def with_profile(env: Mapping[str, str], role: Path | None = None, keep: bool = True) -> dict[str, str]:
    """A copy of ``env`` with :func:`use` applied; ``env``'s own file where it is the user's."""
    out = dict(env)
    use(role, out, keep)
    return out


def default_to_graph(env: MutableMapping[str, str] = os.environ) -> None:
    """The plain graph profile, unless a profiles file is given already (the user's, or one
    of ours that a launcher chose for this process)."""
    if not given(env):
        use(None, env)
    elif users_own(env):
        use(None, env)                    # only mirrors a lone name (see use)


def on_this_host(env: MutableMapping[str, str] = os.environ, force: bool = False) -> None:
    """Keep this process's graph on this host: ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``
    (where ``env`` sets no range; over any range with ``force``), then the plain graph
    profile (:func:`default_to_graph`: the package's import looked at the range before it
    was set). For an entry point that starts ROS nodes; call it before ``rclpy.init``."""
    if force:
        env[_RANGE] = 'LOCALHOST'
    else:
        env.setdefault(_RANGE, 'LOCALHOST')
    default_to_graph(env)
