<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile for diver_follow between processes on one machine.
  With default settings, 768x576 best-effort camera images are mostly lost between
  processes (the default shared-memory segment is too small for a few frames in flight).
  This profile gives the shared-memory transport a 32 MiB segment, and keeps UDPv4 so
  that discovery and other hosts still work. Use it with:
    export FASTRTPS_DEFAULT_PROFILES_FILE=$(ros2 pkg prefix diver_follow)/share/diver_follow/config/fastdds_shm.xml
  (`diver-follow demo` sets it for its processes.)
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>diver_follow_shm</transport_id>
      <type>SHM</type>
      <segment_size>33554432</segment_size>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>diver_follow_udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="diver_follow_participant" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>diver_follow_shm</transport_id>
        <transport_id>diver_follow_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
