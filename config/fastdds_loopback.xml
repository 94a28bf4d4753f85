<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS profile: the topics and services of a process that loads it travel over UDP to
     127.0.0.1 instead of shared memory, so that its death by SIGKILL cannot leave a
     shared-memory port lock that blocks its peers' publish() for seconds (README, "Topics
     over UDP loopback"). Discovery keeps the transports rmw_fastrtps configures. One machine
     only:

       export FASTRTPS_DEFAULT_PROFILES_FILE=<share>/hydro_backstepping/config/fastdds_loopback.xml
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="hydro_backstepping_loopback" is_default_profile="true">
      <rtps>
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
