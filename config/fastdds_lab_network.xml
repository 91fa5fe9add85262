<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS (2.14, as bundled with the ROS 2 Jazzy wheels) profile for a rig PC and
  workstations on a lab network: DDS on ONE named address of this host, plus
  loopback and shared memory for the processes of this host, and nothing on any
  other interface. The rig PC and each workstation get their own copy with their
  own address. docs/lab_network.md has the step-by-step set-up; docs/safety.md
  says what a host on the lab network can do to the rig.

  Two ways to use it:
  - env.sh generates the copy:  ISO_DDS_PROFILE=lab ISO_DDS_ADDRESS=<this host's
    address> ISO_DDS_PEERS="<other hosts' addresses>" source env.sh
    (tools/dds_profile.py fills in the EDIT lines below and writes the result
    under log/dds/, git-ignored; this file stays as it is).
  - or edit a copy by hand (the lines marked EDIT, nothing else) and point
    ISO_DDS_PROFILE (or FASTRTPS_DEFAULT_PROFILES_FILE, without env.sh) at it.
  The addresses below, 192.168.77.10 (this host) and 192.168.77.20 (the other
  host), are examples only.

  As with fastdds_loopback.xml, use ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT
  (env.sh sets it): with LOCALHOST or SUBNET, rmw_fastrtps_cpp 8.4 adds a UDPv4
  transport of its own on top of this profile, bound to 0.0.0.0.

  What each part is for:
  - The builtin transports (UDPv4 on every interface with multicast discovery,
    plus SHM) are disabled.
  - One UDPv4 transport whitelisted to this host's lab address and 127.0.0.1:
    every socket is bound to one of those two addresses, none to 0.0.0.0, so
    nothing is received on or sent from another interface (checked in
    test/test_lab_network.py: a node there holds only sockets on its veth address
    and 127.0.0.1). 127.0.0.1 is whitelisted so that a process of this host on
    the loopback profile (same domain) can still reach a process on this one.
  - Shared memory for data between processes of this host.
  - No multicast: the locator lists name the lab address, so Fast DDS adds no
    multicast locator (with empty lists it would join 239.255.0.1). Discovery is
    unicast to the initial peers: 127.0.0.1 (this host) and the other hosts'
    lab addresses. Fast DDS expands each peer to the metatraffic ports of
    participant ids 0..maxInitialPeersRange-1 of the domain, so the range must
    exceed the number of participants (each rclpy context is one) that run at
    once in one domain on one host. A host that is not in a peer list is still
    found when it names this host in its own list (its announcement carries its
    address), so the rig PC's list may stay empty (then it is found only by the
    hosts that name it; seen in a test run).
    Ports: 7400 + 250*domain + 10 + 2*id (metatraffic), +11 (user data), and
    7000, 7001, ... (Fast DDS gives a reader of each process a port of its own);
    docs/safety.md has a firewall rule for them.
  The address must be one of this host's when a process starts: Fast DDS cannot
  open its receive sockets on an address the host does not have, and such a
  process is then unreachable over UDP (it sends nowhere else either).
  Nothing here encrypts or authenticates: the Fast DDS in these wheels has no
  security plugins. Anyone on the domain and network can read, publish, set
  parameters and call services (docs/safety.md).
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>iso_udpv4_lab</transport_id>
        <type>UDPv4</type>
        <maxInitialPeersRange>32</maxInitialPeersRange>
        <interfaceWhiteList>
          <address>192.168.77.10</address>  <!-- EDIT: this host's address on the rig network -->
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>iso_shm</transport_id>
        <type>SHM</type>
      </transport_descriptor>
    </transport_descriptors>

    <participant profile_name="iso_lab_network_participant" is_default_profile="true">
      <rtps>
        <useBuiltinTransports>false</useBuiltinTransports>
        <userTransports>
          <transport_id>iso_shm</transport_id>
          <transport_id>iso_udpv4_lab</transport_id>
        </userTransports>
        <builtin>
          <initialPeersList>
            <locator>
              <udpv4>
                <address>127.0.0.1</address>
              </udpv4>
            </locator>
            <!-- EDIT: one locator per other host (rig PC, workstations), by its lab address -->
            <locator>
              <udpv4>
                <address>192.168.77.20</address>
              </udpv4>
            </locator>
          </initialPeersList>
          <metatrafficUnicastLocatorList>
            <locator>
              <udpv4>
                <address>192.168.77.10</address>  <!-- EDIT: this host's address, as above -->
              </udpv4>
            </locator>
          </metatrafficUnicastLocatorList>
        </builtin>
        <defaultUnicastLocatorList>
          <locator>
            <udpv4>
              <address>192.168.77.10</address>  <!-- EDIT: this host's address, as above -->
            </udpv4>
          </locator>
        </defaultUnicastLocatorList>
      </rtps>
    </participant>
  </profiles>
</dds>
