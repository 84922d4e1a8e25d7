<?xml version="1.0" encoding="UTF-8" ?>
<!--
  The project's Fast DDS profile (crs_common.ros.fastdds): applied when FASTRTPS_DEFAULT_PROFILES_FILE is unset.
  Fast DDS's reliable writers announce what they have sent (a heartbeat) every 3 s by default, so a sample lost on
  the way (a shared-memory port full while its reader's process is descheduled on a busy machine) is resent only
  after up to 3 s: a 3-s stall of a 100 Hz chain. 100 ms is the period rmw_connextdds chose for the same reason.
  Everything else (the QoS a node asks for) is as rmw_fastrtps sets it.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="crs_pbvs_default_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>100000000</nanosec>
      </heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
