<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS (rmw_fastrtps_cpp, Jazzy's default RMW) participant profile of pkm's processes, set by
  scripts/env.sh as FASTRTPS_DEFAULT_PROFILES_FILE unless the user has set their own.

  Why: a participant that joins (./pkm run, move, watch, ros2 topic echo) found the machine's
  participants only when they next announced themselves, every 3 s by Fast DDS's default: measured
  here, the first controller state reached a new client 0.2-3.3 s after it started (median 1.9 s,
  8 clients), in both LOCALHOST and SUBNET discovery ranges. Announcing every 0.5 s: 0.3-1.0 s.
  Every 0.2 s (December 18, the machine with its recorder and an observer, 10 no-op `./pkm move`
  per batch, alternated): from the client's node to its first controller state, median of each
  batch 0.29-0.55 s (four batches) against 0.60-0.65 s at 0.5 s (two) and 0.24-0.25 s at 0.1 s
  (two); the machine's CPU at rest the same within the noise of 10 s samples (78-87 % of a core).
  The lease (how long a silent participant is kept) stays Fast DDS's 20 s. rmw_fastrtps still sets
  the transports and peers of ROS_AUTOMATIC_DISCOVERY_RANGE over this profile.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="pkm_discovery" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <leaseAnnouncement>
            <sec>0</sec>
            <nanosec>200000000</nanosec>
          </leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
