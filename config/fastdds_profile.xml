<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS participant settings of the hand's processes (doc/performance.md, "Start-up and
  discovery"). The nodes' run() and the hand point FASTRTPS_DEFAULT_PROFILES_FILE here unless
  it is already set. The defaults announce a participant 5 times, 100 ms apart, and then only
  every 3 s, so a participant whose first announcements were missed (a reader started a
  moment too early or too late, a busy core) waited up to 3 s for the next one. Here: 10
  initial announcements 100 ms apart, then one every 0.5 s; the lease is 10 s instead of 20 s.
  A participant on this host costs a few hundred bytes per announcement.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="tcp_muscle_control" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <initialAnnouncements>
              <count>10</count>
              <period>
                <sec>0</sec>
                <nanosec>100000000</nanosec>
              </period>
            </initialAnnouncements>
            <leaseDuration>
              <sec>10</sec>
            </leaseDuration>
            <leaseAnnouncement>
              <sec>0</sec>
              <nanosec>500000000</nanosec>
            </leaseAnnouncement>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
