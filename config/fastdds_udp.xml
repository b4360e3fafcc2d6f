<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS profile used by `ems-dp loop` and the tests: UDP only, no shared-memory transport.
     Shared-memory port files of SIGKILLed processes stay in /dev/shm, and a later participant that
     reuses such a port can be left without data (seen in the planner-kill tests). -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>ems_udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="ems_dp_udp_only" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>ems_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
