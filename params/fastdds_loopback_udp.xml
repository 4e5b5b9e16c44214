<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS participant profile for a real-time (SCHED_FIFO) process on a LOCALHOST stack: UDP on
  127.0.0.1 only, peers sought at 127.0.0.1, no shared memory. macn_nav.placement.real_time
  gives it to the policy node (macn_robot's control_priority, bench/control_latency.py's
  policy-fifo) together with ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT, because under
  LOCALHOST rmw_fastrtps 8.4 (Jazzy) adds its shared-memory transport whatever a profile says.

  Why no shared memory: opening the port of a peer that has just subscribed to one of the
  process's topics runs Fast DDS 2.14's port health check, which can wait a third of a second or
  more while it blocks the process's sends (eProsima/Fast-DDS#6535): the control loop stopped
  for 0.34-0.44 s in 21 of 30 late subscriptions (bench/peer_joins.py). Over UDP no send waits.
  Why the sender thread is SCHED_OTHER: every thread of a process started under chrt is
  real-time, Fast DDS's asynchronous sender too, which waits for a writer's mutex by retrying
  try_lock without sleeping (ros2/rmw_fastrtps#666); beside a real-time thread of the same
  priority on its CPU that holds the mutex, the process livelocks.
  The participants of the other nodes (LOCALHOST) find it and it finds them over 127.0.0.1;
  nothing is sent beyond loopback (test/test_dds_loopback_only.py).
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>macn_nav_loopback_udpv4</transport_id>
      <type>UDPv4</type>
      <maxInitialPeersRange>32</maxInitialPeersRange>
      <interfaceWhiteList>
        <address>127.0.0.1</address>
      </interfaceWhiteList>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="macn_nav_loopback_udp" is_default_profile="true">
    <rtps>
      <builtin>
        <initialPeersList>
          <locator>
            <udpv4>
              <address>127.0.0.1</address>
            </udpv4>
          </locator>
        </initialPeersList>
      </builtin>
      <userTransports>
        <transport_id>macn_nav_loopback_udpv4</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
      <builtin_controllers_sender_thread>
        <scheduling_policy>0</scheduling_policy>
        <priority>0</priority>
      </builtin_controllers_sender_thread>
    </rtps>
  </participant>
</profiles>
