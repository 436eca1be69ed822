<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile for a subscriber (rclpy, RViz, Foxglove bridge) that must receive large
  messages (a 520 KB Livox cloud at 10 Hz) from a RustDDS publisher such as `phantom replay
  - -publish`. RustDDS sends a large sample as back-to-back UDP fragments of the interface MTU,
  without pacing; with Linux's default 208 KiB receive buffer the burst overflows the socket and
  Fast DDS never completes the sample. A 4 MiB listening socket buffer holds several clouds.
  The kernel caps the request at net.core.rmem_max: set it to ≥ 4 MiB
  (deploy/sysctl/60-phantom-dds.conf).

  Use: export FASTRTPS_DEFAULT_PROFILES_FILE=$PREFIX/share/phantom/fastdds/large_messages.xml
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>udp_large_buffers</transport_id>
      <type>UDPv4</type>
      <receiveBufferSize>4194304</receiveBufferSize>
      <sendBufferSize>4194304</sendBufferSize>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="phantom_large_messages" is_default_profile="true">
    <rtps>
      <listenSocketBufferSize>4194304</listenSocketBufferSize>
      <userTransports>
        <transport_id>udp_large_buffers</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
