<?xml version="1.0" encoding="UTF-8" ?>
<!-- The rig's Fast DDS participant settings, used by `needle up` unless FASTDDS_DEFAULT_PROFILES_FILE
     is already set. A node killed with SIGKILL cannot say goodbye: its endpoints stay on everyone's
     graph until its participant lease runs out (20 s by default), and a restarted node's readiness
     check would pass against that ghost. A 2 s lease announced every 0.5 s clears it in 2 s. -->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <participant profile_name="needle_rig" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <leaseDuration><sec>2</sec><nanosec>0</nanosec></leaseDuration>
            <leaseAnnouncement><sec>0</sec><nanosec>500000000</nanosec></leaseAnnouncement>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
