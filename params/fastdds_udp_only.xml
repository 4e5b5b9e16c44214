<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS participant profile for macn_nav robots that want UDP only (no shared memory).

  macn_nav.placement.real_time gives it to a real-time (SCHED_FIFO) process whose discovery is
  not LOCALHOST (under LOCALHOST: fastdds_loopback_udp.xml, which says why no shared memory).
  For every node: export FASTRTPS_DEFAULT_PROFILES_FILE=<share>/macn_nav/params/fastdds_udp_only.xml
  together with ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET or SYSTEM_DEFAULT (a robot whose lidar
  driver or base runs on another computer). Under LOCALHOST, rmw_fastrtps 8.4 (Jazzy) adds its
  shared-memory transport whatever this file says (README "DDS transport").
  Why: a process killed with SIGKILL cannot release Fast DDS shared-memory ports, and Fast DDS
  reports peers stalled by that (eProsima/Fast-DDS#5469); over UDP a dead peer only times out.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>macn_nav_udpv4</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="macn_nav_udp_only" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>macn_nav_udpv4</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
      <!-- As in fastdds_loopback_udp.xml: a real-time policy (control_priority) cannot livelock. -->
      <builtin_controllers_sender_thread>
        <scheduling_policy>0</scheduling_policy>
        <priority>0</priority>
      </builtin_controllers_sender_thread>
    </rtps>
  </participant>
</profiles>
