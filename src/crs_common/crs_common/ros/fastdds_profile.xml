<?xml version="1.0" encoding="UTF-8" ?>
<!--
  The project's Fast DDS profile (crs_common.ros.fastdds): applied when FASTRTPS_DEFAULT_PROFILES_FILE is unset.
  Fast DDS's reliable writers announce what they have sent (a heartbeat) every 3 s by default, so a sample lost on
  the way would be resent only after up to 3 s; 100 ms is the period rmw_connextdds chose. (The 3.1-s stalls of
  scripts/bench_latency.py it was added for turned out to be something else: see crs_common.ros.fastdds.)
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
