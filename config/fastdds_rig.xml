<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS participant defaults for the rig's processes (flexarm rig sets FASTDDS_DEFAULT_PROFILES_FILE to this
     file unless the caller set one). A participant that dies without saying goodbye (SIGKILL, a crash) is dropped
     after leaseDuration: the default 20 s kept a killed tip_tracker's reader on the plant's image writer, and a
     restarted tracker's first deflection came 6.6 s after its restart (2.9 s with these values; docs/benchmarks.md).
     rmw_fastrtps applies ROS_AUTOMATIC_DISCOVERY_RANGE (LOCALHOST) over this profile: it changes no transport. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="flexarm_rig" is_default_profile="true">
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
