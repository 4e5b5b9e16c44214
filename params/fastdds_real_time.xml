<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS participant profile for a real-time (SCHED_FIFO) process: macn_robot's
  control_priority and bench/control_latency.py's policy-fifo give it to the policy node.

  Every thread of a process started under chrt is real-time, Fast DDS's asynchronous sender too,
  which waits for a writer's mutex by retrying try_lock without sleeping (ros2/rmw_fastrtps#666).
  When another real-time thread of the same priority on the same CPU holds that mutex, it never
  runs again and the process livelocks. In SCHED_OTHER the sender is preempted by any real-time
  thread instead. Every other setting stays Fast DDS's default.
  Use in a profiles file of your own: copy the builtin_controllers_sender_thread element.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="macn_nav_real_time" is_default_profile="true">
    <rtps>
      <builtin_controllers_sender_thread>
        <scheduling_policy>0</scheduling_policy>
        <priority>0</priority>
      </builtin_controllers_sender_thread>
    </rtps>
  </participant>
</profiles>
