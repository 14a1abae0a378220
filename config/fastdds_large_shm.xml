<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS (rmw_fastrtps_cpp) profile for a subscriber that must take every message of a free run
  on the same machine: a larger shared-memory segment (what a writer's messages wait in until every
  reader has taken them) and port queue (what a reader's process holds before its receive thread
  takes them) than Fast DDS's defaults (0.5 MiB, 512 messages), which overflow when the receiving
  process is descheduled for a few milliseconds while the node publishes ~50000-100000 messages a
  second. Both the node's process and the subscriber's need it (docs/node.md, "A Python subscriber"):

    FASTRTPS_DEFAULT_PROFILES_FILE=config/fastdds_large_shm.xml ros2 run spherical_joint_sim node ...

  UDP is kept on the loopback interface only (as the benchmarks run): remove the whitelist to reach
  other machines.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>large_shm</transport_id>
      <type>SHM</type>
      <segment_size>8388608</segment_size>
      <port_queue_capacity>16384</port_queue_capacity>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>udp_loopback</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="large_shm" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>large_shm</transport_id>
        <transport_id>udp_loopback</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
