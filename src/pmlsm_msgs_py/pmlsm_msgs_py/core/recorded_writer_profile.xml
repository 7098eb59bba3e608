<?xml version="1.0" encoding="UTF-8" ?>
<!-- The graph's writers while a recorder of its own process records it (pmlsm launch
     record, one process per node): a reliable writer learns what a reader has received
     from the reader's acknowledgement, which answers the writer's heartbeat, by default
     every 3 s. The sim waits for the recorder's acknowledgements every 250 lockstep samples
     (so that it never falls the writers' 1000-sample history behind), and each wait cost
     1-3 s: a recorded lockstep graph ran at 0.086 x real time against 0.6 x unrecorded
     (2026-12-18). With a heartbeat every 10 ms a wait costs about that. Set by pmlsm launch
     unless the user has a Fast DDS profiles file of their own. -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <data_writer profile_name="pmlsm_recorded_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod>
          <sec>0</sec>
          <nanosec>10000000</nanosec>
        </heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
