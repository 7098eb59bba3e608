"""The Fast DDS profiles of the graph's processes (pmlsm_msgs_py.core.dds_profiles): on one host
every one makes the process receive over loopback UDP only and keeps what its roles' files
say (a composed process recorded from outside keeps both roles); off one host each role's
file is used as shipped; the user's own file always wins."""
from __future__ import annotations

import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from pmlsm_msgs_py.core import dds_profiles

F = 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'
NS = {'f': F}
LOCAL = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}
ROLE_IDS = lambda r: 'graph' if r is None else r.stem      # noqa: E731


def loopback_locators(root: ET.Element) -> list[str]:
    """The addresses of the default participant's default unicast locators (kind udpv4 only)."""
    found = [p for p in root.findall('.//f:participant', NS) if p.get('is_default_profile') == 'true']
    assert len(found) == 1
    locators = found[0].findall('f:rtps/f:defaultUnicastLocatorList/f:locator', NS)
    assert all([c.tag for c in loc] == [f'{{{F}}}udpv4'] for loc in locators)
    return [loc.findtext('f:udpv4/f:address', namespaces=NS) for loc in locators]


def role_parts(root: ET.Element) -> list[bytes]:
    """What a role's file says besides the locator: its writer and reader profiles and its
    participant properties."""
    parts = [ET.tostring(e) for kind in ('data_writer', 'data_reader') for e in root.iter(f'{{{F}}}{kind}')]
    return parts + [ET.tostring(e) for e in root.iter(f'{{{F}}}propertiesPolicy')]


@pytest.mark.parametrize('role', [None, *dds_profiles.ROLES], ids=ROLE_IDS)
def test_on_one_host_every_profile_receives_over_loopback_udp_only_and_keeps_its_role(role):
    path = dds_profiles.profile_for(role, LOCAL)
    root = ET.parse(path).getroot()
    assert loopback_locators(root) == ['127.0.0.1']
    assert role_parts(root) == (role_parts(ET.parse(role).getroot()) if role is not None else [])
    stat = path.stat()
    assert dds_profiles.profile_for(role, LOCAL) == path
    assert (path.stat().st_ino, path.stat().st_mtime_ns) == (stat.st_ino, stat.st_mtime_ns), 'written again'


def test_a_composed_process_recorded_from_outside_keeps_both_roles():
    env = dds_profiles.with_profile(LOCAL, keep=False)                  # pmlsm launch's node environment
    env = dds_profiles.with_profile(env, dds_profiles.RECORDED_WRITERS)  # recorded from outside
    dds_profiles.use(dds_profiles.COMPOSED, env)                         # the composed process itself
    root = ET.parse(env['FASTRTPS_DEFAULT_PROFILES_FILE']).getroot()
    assert loopback_locators(root) == ['127.0.0.1']
    assert role_parts(root) == role_parts(ET.parse(dds_profiles.RECORDED_WRITERS).getroot()) + \
        role_parts(ET.parse(dds_profiles.COMPOSED).getroot())
    fresh = dds_profiles.with_profile(env, keep=False)                   # a child of it starts plain
    assert role_parts(ET.parse(fresh['FASTRTPS_DEFAULT_PROFILES_FILE']).getroot()) == []


@pytest.mark.parametrize('role', [None, *dds_profiles.ROLES], ids=ROLE_IDS)
@pytest.mark.parametrize('env', [{'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET'}, {},
                                 {**LOCAL, 'ROS_STATIC_PEERS': '127.0.0.1;10.77.0.2'}],
                         ids=['subnet', 'unset', 'localhost-with-a-remote-peer'])
def test_off_one_host_a_role_gets_its_file_as_shipped(role, env):
    assert not dds_profiles.loopback_only(env)
    assert dds_profiles.profile_for(role, env) == role


def test_loopback_static_peers_keep_the_graph_on_one_host():
    assert dds_profiles.loopback_only({**LOCAL, 'ROS_STATIC_PEERS': '127.0.0.1; localhost;::1'})
    assert not dds_profiles.loopback_only({**LOCAL, 'ROS_STATIC_PEERS': 'bench-pc'})


def test_across_hosts_a_file_of_ours_loses_the_loopback_locator():
    graph = dds_profiles.with_profile(LOCAL)
    across = dds_profiles.with_profile({**graph, 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET'})
    root = ET.parse(across['FASTRTPS_DEFAULT_PROFILES_FILE']).getroot()
    assert not root.findall('.//f:defaultUnicastLocatorList', NS)


def test_importing_the_package_gives_a_process_the_graph_profile():
    code = 'import os, pmlsm_msgs_py; print(os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE"))'
    env = {k: v for k, v in os.environ.items() if k not in dds_profiles.VARIABLES}
    env.update(LOCAL)
    out = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True, text=True, timeout=60, check=True)
    assert out.stdout.strip() == str(dds_profiles.profile_for(None, LOCAL))


def test_the_graph_profile_is_the_default_only_where_no_file_is_given():
    env = dict(LOCAL)
    dds_profiles.default_to_graph(env)
    assert {env[v] for v in dds_profiles.VARIABLES} == {str(dds_profiles.profile_for(None, LOCAL))}
    chosen = dds_profiles.with_profile(LOCAL, dds_profiles.RECORDED_WRITERS)
    env = dict(chosen)
    dds_profiles.default_to_graph(env)          # a launcher chose this process's profile
    assert env == chosen
    mine = {**LOCAL, 'FASTRTPS_DEFAULT_PROFILES_FILE': '/etc/mine.xml'}
    env = dict(mine)
    dds_profiles.default_to_graph(env)
    assert env == {**mine, 'FASTDDS_DEFAULT_PROFILES_FILE': '/etc/mine.xml'}


def test_the_users_own_file_wins_and_a_lone_name_reaches_the_fast_dds_that_reads_the_other():
    graph = dds_profiles.with_profile(LOCAL)
    for mine in ({**LOCAL, 'FASTDDS_DEFAULT_PROFILES_FILE': '/etc/mine.xml'},
                 {**graph, 'FASTRTPS_DEFAULT_PROFILES_FILE': '/etc/mine.xml'}):
        assert dds_profiles.users_own(mine)
        env = dict(mine)
        assert dds_profiles.use(dds_profiles.COMPOSED, env) is False
        assert env.get('FASTRTPS_DEFAULT_PROFILES_FILE') == '/etc/mine.xml'
        assert dds_profiles.with_profile(mine, dds_profiles.COMPOSED) == env
    assert not dds_profiles.users_own({'FASTRTPS_DEFAULT_PROFILES_FILE': ''})


def test_a_directory_of_someone_elses_is_not_used(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(dds_profiles.tempfile, 'gettempdir', lambda: str(tmp_path))
    taken = tmp_path / f'pmlsm-dds-profiles-{os.getuid()}'
    taken.mkdir(mode=0o755)
    taken.chmod(0o755)
    dds_profiles._generated_dir.cache_clear()
    try:
        path = dds_profiles.profile_for(None, LOCAL)
        assert path.parent != taken and Path(path).is_file()
        assert 'not a directory of this user' in capsys.readouterr().err
        assert dds_profiles.profile_for(None, LOCAL).parent == path.parent     # once per process
    finally:
        dds_profiles._generated_dir.cache_clear()


def test_a_profile_that_cannot_be_written_is_a_warning_and_changes_nothing(monkeypatch, capsys):
    def refuse(*_args):
        raise OSError(28, 'No space left on device')
    monkeypatch.setattr(dds_profiles, 'profile_for', refuse)
    env = dict(LOCAL)
    assert dds_profiles.use(dds_profiles.COMPOSED, env) is False
    assert env == LOCAL
    assert 'no Fast DDS profile for this process' in capsys.readouterr().err
    dds_profiles.default_to_graph(env)          # what the package's import does: no exception
    assert env == LOCAL


def test_an_entry_point_keeps_its_graph_on_this_host_and_a_range_set_stays():
    env: dict[str, str] = {}
    dds_profiles.on_this_host(env)
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert {env[v] for v in dds_profiles.VARIABLES} == {str(dds_profiles.profile_for(None, LOCAL))}
    subnet = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET'}
    env = dict(subnet)
    dds_profiles.on_this_host(env)
    assert env == subnet                        # the user's range, and no loopback profile under it
    dds_profiles.on_this_host(env, force=True)
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert {env[v] for v in dds_profiles.VARIABLES} == {str(dds_profiles.profile_for(None, LOCAL))}


def test_a_profile_worked_out_once_is_written_again_where_it_went_missing(tmp_path, monkeypatch):
    monkeypatch.setattr(dds_profiles.tempfile, 'gettempdir', lambda: str(tmp_path))   # not the files in use
    dds_profiles._generated_dir.cache_clear()
    try:
        path = dds_profiles.profile_for(dds_profiles.COMPOSED, LOCAL)
        assert path.parent.parent == tmp_path
        text = path.read_text()
        path.unlink()                           # e.g. a cleaner of the temporary directory
        assert dds_profiles.profile_for(dds_profiles.COMPOSED, LOCAL) == path
        assert path.read_text() == text
    finally:
        dds_profiles._generated_dir.cache_clear()
