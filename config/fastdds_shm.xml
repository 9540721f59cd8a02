<?xml version="1.0" encoding="UTF-8"?>
<!-- Fast DDS profile for clhbvs_ros (FASTRTPS_DEFAULT_PROFILES_FILE, set by .venv/env.sh):
     a 10 MB shared-memory segment, so that 640x480 rgb8 images (921,600 B) cross processes
     in ~3 ms instead of ~13 ms; UDPv4 stays available for other hosts. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>clhbvs_shm</transport_id>
      <type>SHM</type>
      <segment_size>10485760</segment_size>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>clhbvs_udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="clhbvs_participant" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>clhbvs_shm</transport_id>
        <transport_id>clhbvs_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
