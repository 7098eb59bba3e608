"""The Fast DDS profiles of the graph's processes (pmlsm_msgs_py.dds_profiles): on one host
every one makes the process receive over loopback UDP only and keeps what its role's file
says; across hosts each role's file is used as shipped; the user's own file always wins."""
from __future__ import annotations

import os
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest

from pmlsm_msgs_py import dds_profiles

NS = {'f': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}
LOCAL = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}


def default_participant(root: ET.Element) -> ET.Element:
    found = [p for p in root.findall('.//f:participant', NS) if p.get('is_default_profile') == 'true']
    assert len(found) == 1
    return found[0]


def without_locator(root: ET.Element) -> ET.Element:
    for rtps in root.iter(f'{{{NS["f"]}}}rtps'):
        for locators in rtps.findall('f:defaultUnicastLocatorList', NS):
            rtps.remove(locators)
    return root


@pytest.mark.parametrize('role', [None, *dds_profiles.ROLES], ids=lambda r: 'graph' if r is None else r.stem)
def test_on_one_host_every_profile_receives_over_loopback_udp_only_and_keeps_its_role(role):
    path = dds_profiles.profile_for(role, LOCAL)
    root = ET.parse(path).getroot()
    locators = default_participant(root).findall('f:rtps/f:defaultUnicastLocatorList/f:locator', NS)
    assert len(locators) == 1, f'{path.name}: exactly one default unicast locator'
    assert [child.tag.split('}')[1] for child in locators[0]] == ['udpv4']
    assert locators[0].findtext('f:udpv4/f:address', namespaces=NS) == '127.0.0.1'
    if role is not None:       # everything else is the role's file as shipped
        shipped = ET.parse(role).getroot()
        generated = without_locator(root)
        for kind in ('data_writer', 'data_reader'):
            assert [ET.tostring(e) for e in generated.iter(f'{{{NS["f"]}}}{kind}')] == \
                [ET.tostring(e) for e in shipped.iter(f'{{{NS["f"]}}}{kind}')]
        props = [(p.findtext('f:name', namespaces=NS), p.findtext('f:value', namespaces=NS))
                 for p in shipped.iter(f'{{{NS["f"]}}}property')]
        assert props == [(p.findtext('f:name', namespaces=NS), p.findtext('f:value', namespaces=NS))
                         for p in generated.iter(f'{{{NS["f"]}}}property')]
    assert dds_profiles.profile_for(role, LOCAL) == path          # written once per content


@pytest.mark.parametrize('role', [None, *dds_profiles.ROLES], ids=lambda r: 'graph' if r is None else r.stem)
def test_across_hosts_a_role_gets_its_file_as_shipped(role):
    assert dds_profiles.profile_for(role, {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET'}) == role
    assert dds_profiles.profile_for(role, {}) == role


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
    chosen = {**LOCAL, **{v: str(dds_profiles.profile_for(dds_profiles.RECORDED_WRITERS, LOCAL))
                          for v in dds_profiles.VARIABLES}}
    env = dict(chosen)
    dds_profiles.default_to_graph(env)          # a launcher chose this process's profile
    assert env == chosen
    mine = {**LOCAL, 'FASTRTPS_DEFAULT_PROFILES_FILE': '/etc/mine.xml'}
    env = dict(mine)
    dds_profiles.default_to_graph(env)
    assert env == mine


def test_one_of_our_profiles_replaces_another_but_never_the_users_own():
    graph = dds_profiles.with_profile(LOCAL)
    composed = dds_profiles.with_profile(graph, dds_profiles.COMPOSED)
    want = str(dds_profiles.profile_for(dds_profiles.COMPOSED, LOCAL))
    assert {composed[v] for v in dds_profiles.VARIABLES} == {want}
    across = dds_profiles.with_profile({**graph, 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET'})
    assert not dds_profiles.given(across)       # a loopback file would cut the other host off
    for mine in ({**LOCAL, 'FASTDDS_DEFAULT_PROFILES_FILE': '/etc/mine.xml'},
                 {**graph, 'FASTRTPS_DEFAULT_PROFILES_FILE': '/etc/mine.xml'}):
        assert dds_profiles.users_own(mine)
        assert dds_profiles.with_profile(mine, dds_profiles.COMPOSED) == mine
        env = dict(mine)
        assert dds_profiles.use(dds_profiles.COMPOSED, env) is False
        assert env == mine
    assert not dds_profiles.users_own({'FASTRTPS_DEFAULT_PROFILES_FILE': ''})
