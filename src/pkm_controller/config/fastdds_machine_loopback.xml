<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS participant profile of the machine's own processes (controller, watchdog, plant,
  aggregator, scene, recorder, live view) in the default, this-host-only discovery when they run
  on UDP only: `./pkm up` with its udp-only option (pkm_controller.dds_transport) sets it as
  FASTRTPS_DEFAULT_PROFILES_FILE with
  ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT for them, so that rmw_fastrtps applies it as it is.
  Clients (./pkm move, run, ros2 topic echo, Foxglove) keep LOCALHOST and find the machine as
  before: the same discovery ports on 127.0.0.1, announced every 0.2 s (fastdds_discovery.xml).

  Why UDP only: with LOCALHOST, rmw_fastrtps gives every participant Fast DDS's shared-memory
  transport. A subscriber that stops reading for over a second (Ctrl-Z on `ros2 topic echo`, a
  SIGSTOPped or starved viewer) has its port marked dead, and every writer that then publishes to
  it reopens the port and checks its listener, up to 1 s per try and two tries, inside the
  publish call: measured here, the controller's control loop 2.0 s late (1 249 periods skipped),
  every stream silent 2 s. A UDP send to a socket nobody reads only fills that socket's buffer
  and is dropped. Not the default: each publish then costs the loop thread one datagram per
  subscriber (README, "Transport", for the measurements and what still waits).

  Loopback only: every socket on 127.0.0.1 (interfaceWhiteList), discovery by unicast to the
  participant ports of 127.0.0.1 (32 of them, as rmw's LOCALHOST), no multicast.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>pkm_loopback_udp</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList>
        <address>127.0.0.1</address>
      </interfaceWhiteList>
      <maxInitialPeersRange>32</maxInitialPeersRange>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="pkm_machine_loopback" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>pkm_loopback_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
      <builtin>
        <!-- A unicast metatraffic locator: Fast DDS then listens on no multicast address. -->
        <metatrafficUnicastLocatorList>
          <locator>
            <udpv4>
              <address>127.0.0.1</address>
            </udpv4>
          </locator>
        </metatrafficUnicastLocatorList>
        <initialPeersList>
          <locator>
            <udpv4>
              <address>127.0.0.1</address>
            </udpv4>
          </locator>
        </initialPeersList>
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
