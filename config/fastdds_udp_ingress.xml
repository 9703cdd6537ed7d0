<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile for a ROS 2 process that may be frozen while the joint runs (a debugger, a GUI,
  a slow recorder, a process stopped with SIGSTOP): its subscriptions receive user data over UDP
  on 127.0.0.1 only, so it opens no shared-memory port another process could have to wait on.

  Under ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST rmw_fastrtps always adds Fast DDS's shared-memory
  transport. A publisher whose shared-memory peer is frozen can be held for up to 1 s (the port's
  health check) in its publish call, and so can every callback of its executor: measured here,
  the angle sensor's joint_states publish held 1.01 s and 2.01 s. A process with this profile
  advertises no shared-memory locator, so publishers reach it over UDP, where a frozen
  receiver only loses datagrams. Cost: a UDP hop instead of shared memory for what it receives.

  Use (the variable's name depends on the Fast DDS of the distribution):
    Fast DDS 3 (Kilted and later):  FASTDDS_DEFAULT_PROFILES_FILE=<this file>
    Fast DDS 2 (Humble, Jazzy):     FASTRTPS_DEFAULT_PROFILES_FILE=<this file>
  Set it for the process that may freeze only (the loop's own processes keep shared memory).
  Installed as share/pam_control/config/fastdds_udp_ingress.xml; see msg_docs/README.md
  ("A process that may freeze").
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="pam_udp_ingress" is_default_profile="true">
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
