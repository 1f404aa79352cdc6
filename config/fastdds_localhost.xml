<?xml version="1.0" encoding="UTF-8"?>
<!--
  gait_support: keep DDS discovery and data on this machine.

  Default participant profile for every node and test (FASTDDS_DEFAULT_PROFILES_FILE points here;
  gait_support.rosenv.ros_environment() and scripts/ros_env.sh set it, together with
  ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT so that rmw_fastrtps leaves this profile alone).
  What it does: discovery and data both go by UDPv4 on 127.0.0.1 (the default unicast locator
  below is UDP, so the participants announce no shared-memory locator and none is used for data;
  the SHM transport is declared but carries nothing), no multicast: discovery by unicast to
  initial peers on 127.0.0.1, and participants announce every 0.5 s so a late joiner is found
  quickly.

  Shared-memory data was tried and dropped: after a kill -9 of the decomposition node, its
  restarted successor got frames out again only after a median of 2-6 s (up to 20 s) against
  0.44-0.47 s over UDP (benchmarks/restart_delay.py). Probably the new node takes the dead one's
  shared-memory port number and the replay keeps writing into the old port until Fast DDS's port
  health check gives it up (not verified).

  Socket buffers of 4 MiB (the UDP transport's sendBufferSize / receiveBufferSize): with the
  kernel default (208 KiB, ~12 ms of the 1 kHz streams) the logger's socket overflowed whenever
  its receive thread waited a few ms for a CPU (160-5400 datagrams per 60-s soak at 1 kHz, none
  with 4 MiB); reliable DDS resends them, late. The kernel caps a request at net.core.rmem_max /
  wmem_max (4 MiB here; a 16 MiB request still starts, with 4 MiB).
-->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>gait_support_shm</transport_id>
        <type>SHM</type>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>gait_support_udp_loopback</transport_id>
        <type>UDPv4</type>
        <!-- initial peers are tried on the ports of participant ids 0..31 (default only 0..3) -->
        <maxInitialPeersRange>32</maxInitialPeersRange>
        <sendBufferSize>4194304</sendBufferSize>
        <receiveBufferSize>4194304</receiveBufferSize>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>

    <participant profile_name="gait_support_localhost" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>gait_support_shm</transport_id>
          <transport_id>gait_support_udp_loopback</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <defaultUnicastLocatorList>
          <locator>
            <udpv4>
              <address>127.0.0.1</address>
            </udpv4>
          </locator>
        </defaultUnicastLocatorList>
        <builtin>
          <avoid_builtin_multicast>true</avoid_builtin_multicast>
          <discovery_config>
            <discoveryProtocol>SIMPLE</discoveryProtocol>
            <leaseDuration>
              <sec>10</sec>
            </leaseDuration>
            <leaseAnnouncement>
              <sec>0</sec>
              <nanosec>500000000</nanosec>
            </leaseAnnouncement>
          </discovery_config>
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
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
