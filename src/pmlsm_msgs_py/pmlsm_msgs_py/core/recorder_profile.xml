<?xml version="1.0" encoding="UTF-8" ?>
<!-- The recorder's readers keep every sample until the recorder has taken it: no resource
     limit (0 = unlimited) beside its KEEP_ALL history on reliable topics. Without it a
     reader keeps at most 5000 samples, and with KEEP_LAST 1000 (as before) only 1000: a
     recorder whose Python thread fell that far behind on a loaded machine lost the oldest
     (a bag once held 19906 of 19999 commands). Set by pmlsm_msgs_py.recording.recorder unless the
     user has a Fast DDS profiles file of their own. -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <data_reader profile_name="pmlsm_recorder_reader" is_default_profile="true">
      <topic>
        <resourceLimitsQos>
          <max_samples>0</max_samples>
          <max_instances>0</max_instances>
          <max_samples_per_instance>0</max_samples_per_instance>
          <allocated_samples>1000</allocated_samples>
        </resourceLimitsQos>
      </topic>
      <historyMemoryPolicy>DYNAMIC_REUSABLE</historyMemoryPolicy>
    </data_reader>
  </profiles>
</dds>
