<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile for one host: a 16 MB shared-memory segment so that 640x480 images
  (0.9 MB rgb8, 1.2 MB 32FC1) travel between processes in one piece instead of being
  fragmented into 64 kB UDP datagrams. UDPv4 stays enabled for discovery and for peers on
  other hosts. Selected with FASTRTPS_DEFAULT_PROFILES_FILE (read by Fast DDS 2.x in Jazzy).
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>ap_shm</transport_id>
      <type>SHM</type>
      <segment_size>16777216</segment_size>
      <maxMessageSize>16000000</maxMessageSize>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>ap_udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="ap_participant" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>ap_shm</transport_id>
        <transport_id>ap_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
