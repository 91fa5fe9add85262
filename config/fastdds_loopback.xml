<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS (2.14, as bundled with the ROS 2 Jazzy wheels) profile that keeps all
  DDS traffic of this project on the loopback interface.

  Loaded by every participant through FASTRTPS_DEFAULT_PROFILES_FILE (env.sh and
  test/conftest.py set it); the participant profile is the default one, so
  rmw_fastrtps_cpp applies it to every node without any code change.
  Use it with ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT: with LOCALHOST,
  rmw_fastrtps_cpp 8.4 adds a UDPv4 transport of its own that binds send
  sockets to 0.0.0.0 and to the other interfaces' addresses.

  Checked (ss -uanp, /proc/net/udp; test/test_interfaces.py checks it in every
  run): a node on domain 157 holds only UDP sockets on 127.0.0.1 - metatraffic
  and user unicast 127.0.0.1:46660/46661 (participant id 0), one send socket on
  127.0.0.1:<ephemeral>, and 127.0.0.1:7000 (a DataReader's own receive
  port, 7001... for the next process) - and nothing on 0.0.0.0, on the
  machine's other address or on multicast; two such nodes discover each other.

  - The builtin transports (UDPv4 on all interfaces, with multicast discovery,
    plus SHM) are disabled.
  - One UDPv4 transport whitelisted to 127.0.0.1: its unicast sockets are bound
    to 127.0.0.1, not 0.0.0.0.
  - Shared memory for data between processes of this host.
  - No multicast locators: discovery is unicast to the initial peer 127.0.0.1,
    which Fast DDS expands to the metatraffic ports of participant ids
    0..maxInitialPeersRange-1 of the domain. Participants only find each other
    through that list, so the range must exceed the number of participants that
    run at once in one domain (each rclpy context is one participant).
    Ports: 7400 + 250*domain + 10 + 2*id (metatraffic), +11 (user data), so with
    32 ids every domain 0..232 fits below 65535.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>iso_udpv4_loopback</transport_id>
        <type>UDPv4</type>
        <maxInitialPeersRange>32</maxInitialPeersRange>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>iso_shm</transport_id>
        <type>SHM</type>
      </transport_descriptor>
    </transport_descriptors>

    <participant profile_name="iso_loopback_participant" is_default_profile="true">
      <rtps>
        <useBuiltinTransports>false</useBuiltinTransports>
        <userTransports>
          <transport_id>iso_shm</transport_id>
          <transport_id>iso_udpv4_loopback</transport_id>
        </userTransports>
        <builtin>
          <initialPeersList>
            <locator>
              <udpv4>
                <address>127.0.0.1</address>
              </udpv4>
            </locator>
          </initialPeersList>
          <metatrafficUnicastLocatorList>
            <locator>
              <udpv4>
                <address>127.0.0.1</address>
              </udpv4>
            </locator>
          </metatrafficUnicastLocatorList>
        </builtin>
        <defaultUnicastLocatorList>
          <locator>
            <udpv4>
              <address>127.0.0.1</address>
            </udpv4>
          </locator>
        </defaultUnicastLocatorList>
      </rtps>
    </participant>
  </profiles>
</dds>
