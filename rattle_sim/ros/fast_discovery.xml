<?xml version="1.0" encoding="UTF-8" ?>
<!-- The participant of a rattle_sim test session announces itself every 0.5 s (Fast DDS's
     default: 3 s), so that a node started after it discovers it within half a second. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="rattle_sim_test_session" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <leaseAnnouncement>
            <sec>0</sec>
            <nanosec>500000000</nanosec>
          </leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
