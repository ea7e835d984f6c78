<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile of a node system that spans several hosts (`symlearn up --discovery subnet`):
  discovery and user data over UDPv4 on every interface, no shared memory. Fast DDS's built-in
  transports are replaced, not added to: the shared-memory files a SIGKILLed process leaves in
  /dev/shm are what broke rediscovery on one host (docs/reliability.md, "Rediscovery"), and a
  host's nodes reach each other over its loopback interface as well as over UDP. Discovery is
  multicast on the subnet, or unicast to ROS_STATIC_PEERS (`symlearn up --peer HOST`).
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>symlearn_udpv4</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="symlearn_udp" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>symlearn_udpv4</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
