<?xml version="1.0"?>
<!--
  The simulator link's own messages: what no standard MAVLink message carries.
  Message ids 53000-53099 (not allocated to any dialect in mavlink/mavlink's all.xml).
  Compiled by mavlink-bindgen in link/build.rs into link::sitl.
-->
<mavlink>
  <version>3</version>
  <dialect>53</dialect>
  <messages>
    <message id="53000" name="RANGE_SCAN">
      <description>One row of a 3-D range sensor's scan (a lidar or a depth camera): the ranges along rays at one elevation, evenly spaced in azimuth, in the sensor frame (the body frame, FRD, at the vehicle's centre). A scan is `rows` messages with the same time_usec. OBSTACLE_DISTANCE carries a horizontal fan only and OBSTACLE_DISTANCE_3D obstacle points only; free space needs the rays that returned nothing too.</description>
      <field type="uint64_t" name="time_usec" units="us">Time of the scan (simulation time, as HIL_SENSOR's).</field>
      <field type="float" name="elevation" units="rad">Elevation of this row's rays above the body x-y plane (up positive: towards -z).</field>
      <field type="float" name="azimuth_start" units="rad">Azimuth of the first ray, from body x (forward) towards body y (right).</field>
      <field type="float" name="azimuth_increment" units="rad">Azimuth step between consecutive rays.</field>
      <field type="float" name="max_range" units="m">Maximum range: a ray that hits nothing within it reads UINT16_MAX.</field>
      <field type="uint16_t[100]" name="ranges" units="mm">Ranges of the first `count` rays; UINT16_MAX: no return within max_range.</field>
      <field type="uint8_t" name="row">Index of this row in the scan (0 = lowest elevation).</field>
      <field type="uint8_t" name="rows">Rows in the scan.</field>
      <field type="uint8_t" name="count">Rays in this row (at most 100).</field>
    </message>
  </messages>
</mavlink>
