<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS (rmw_fastrtps_cpp) profile for large messages: depth-camera point clouds of
  1-30 MB over best effort. Give it to BOTH sides, the camera driver and ik_node:

    export FASTRTPS_DEFAULT_PROFILES_FILE=<ik_node share>/dds/large_data.xml

  Why: on one machine Fast DDS moves a message through the writer's shared-memory
  segment, 512 KB by default. A cloud of 1 MB or more is cut into 64 KB fragments that
  fill that segment faster than the reader frees it; under best effort a fragment that
  finds no room is dropped, and with it the whole cloud (measured: 3.6 MB clouds, 5 of
  40 arrived with the default; 40 of 40 with this profile on both sides). The segment
  below holds several 12 MB clouds; a 1080p camera (33 MB a cloud) needs 128 MB or more,
  and a container needs a /dev/shm that large (the shm-size option of docker run).
  Between machines the UDP buffers matter instead: the kernel caps them at
  net.core.rmem_max / wmem_max, which the ROS 2 DDS tuning page says how to raise.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>ik_node_shm_large</transport_id>
      <type>SHM</type>
      <segment_size>67108864</segment_size>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>ik_node_udp_large</transport_id>
      <type>UDPv4</type>
      <sendBufferSize>4194304</sendBufferSize>
      <receiveBufferSize>4194304</receiveBufferSize>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="ik_node_large_data" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>ik_node_shm_large</transport_id>
        <transport_id>ik_node_udp_large</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
