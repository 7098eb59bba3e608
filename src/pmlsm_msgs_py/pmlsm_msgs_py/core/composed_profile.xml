<?xml version="1.0" encoding="UTF-8" ?>
<!-- The composed graph's process (every node in one process, its control topics handed over
     in-process by pmlsm_msgs_py.runtime.intra): the process's DDS readers do not match its own DDS
     writers (Fast DDS "fastdds.ignore_local_endpoints", 2.10 and later). A message of the
     graph then reaches a node of the same process once, in-process, also while a reader in
     another process (ros2 topic echo, a recorder, a probe) takes the same topic through DDS;
     writers in other processes still reach the process's readers. Without it, an outside
     reader of a topic sent the whole topic back through DDS, to the process's own readers
     too: with one `pmlsm topic hz /pmlsm/drive/state` beside a composed real-time run the
     graph missed 18-39 % of its deadlines and held every axis, against 0.07-0.18 % with it
     (2 runs each, 2026-12-21 19:35, doc/results.md). Set by
     pmlsm_msgs_py.runtime.main.run_nodes for a composed process unless the user has a Fast DDS
     profiles file of their own (pmlsm_msgs_py.runtime.intra finds out which holds). -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="pmlsm_composed_participant" is_default_profile="true">
      <rtps>
        <propertiesPolicy>
          <properties>
            <property>
              <name>fastdds.ignore_local_endpoints</name>
              <value>true</value>
            </property>
          </properties>
        </propertiesPolicy>
      </rtps>
    </participant>
  </profiles>
</dds>
