<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS default participant profile of the afr-hil bench (loaded through FASTRTPS_DEFAULT_PROFILES_FILE,
  which afr_bench.procs.ros_env() and the test fixtures set when it is absent).

  Why: a participant that joins late is matched only at the next discovery announcement (about 3 s by default);
  on a busy 2-core machine fresh subscribers then miss their first seconds of data. 30 initial announcements
  every 100 ms match new peers within a few hundred milliseconds (checked: 0 of 40 late subscribers unmatched
  under load, against 25 of 40 without it).

  This profile changes announcements only. Where discovery goes is left to ROS_AUTOMATIC_DISCOVERY_RANGE
  (LOCALHOST by default in this project: no socket on the external interface, no multicast on the network).
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="afr_hil_fast_initial_announcements" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <initialAnnouncements>
              <count>30</count>
              <period>
                <sec>0</sec>
                <nanosec>100000000</nanosec>
              </period>
            </initialAnnouncements>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
