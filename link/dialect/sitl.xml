<?xml version="1.0"?>
<!--
  The simulator link's own messages: what no standard MAVLink message carries (a 3-D range scan, stereo feature observations).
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
    <message id="53001" name="STEREO_FEATURES">
      <description>Part of one stereo camera frame's feature observations: per feature a persistent id (the landmark it is a view of) and its pixel coordinates in the left and right rectified images. A frame is `parts` messages with the same time_usec (a frame without features is one message with count 0). No standard message carries feature tracks (ODOMETRY and VISION_POSITION_ESTIMATE carry a pose already estimated).</description>
      <field type="uint64_t" name="time_usec" units="us">Time the images were taken (simulation time, as HIL_SENSOR's).</field>
      <field type="uint32_t[20]" name="id">Feature ids of the first `count` entries.</field>
      <field type="uint16_t[20]" name="u_left">Left image column, 1/16 px, from the left edge.</field>
      <field type="uint16_t[20]" name="v_left">Left image row, 1/16 px, from the top edge.</field>
      <field type="uint16_t[20]" name="u_right">Right image column, 1/16 px.</field>
      <field type="uint16_t[20]" name="v_right">Right image row, 1/16 px.</field>
      <field type="uint8_t" name="part">Index of this message in the frame.</field>
      <field type="uint8_t" name="parts">Messages in the frame.</field>
      <field type="uint8_t" name="count">Features in this message (at most 20).</field>
    </message>
  </messages>
</mavlink>
