<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS profile: a process that loads it has no shared-memory transport at all. Its
     topics, services and discovery travel over UDP on 127.0.0.1 alone, so that its death by
     SIGKILL (or a SIGSTOP) cannot leave a shared-memory port lock held, its own or a peer's,
     that blocks the other processes' publish() for a second or more (docs/install.md, "Topics over UDP
     loopback"). Its peers keep their transports and reach it over UDP. One machine only.

     Load it with ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT: under LOCALHOST rmw_fastrtps
     adds its own shared-memory and UDP transports to the profile's. The profile keeps
     discovery on this host itself: announcements go to 127.0.0.1 only, never to multicast.

       export ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT
       export FASTRTPS_DEFAULT_PROFILES_FILE=<share>/hydro_backstepping/config/fastdds_loopback.xml
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>udp_loopback</transport_id>
        <type>UDPv4</type>
        <!-- Announce to the first 32 participants' ports of the domain, as rmw_fastrtps
             does under LOCALHOST: about one participant a ROS process. -->
        <maxInitialPeersRange>32</maxInitialPeersRange>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="hydro_backstepping_loopback" is_default_profile="true">
      <rtps>
        <useBuiltinTransports>false</useBuiltinTransports>
        <userTransports>
          <transport_id>udp_loopback</transport_id>
        </userTransports>
        <builtin>
          <!-- A unicast metatraffic locator and no multicast one: no multicast listening. -->
          <metatrafficUnicastLocatorList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </metatrafficUnicastLocatorList>
          <initialPeersList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </initialPeersList>
        </builtin>
        <defaultUnicastLocatorList>
          <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
        </defaultUnicastLocatorList>
      </rtps>
    </participant>
  </profiles>
</dds>
