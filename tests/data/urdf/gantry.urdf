<?xml version="1.0"?>
<!-- Test fixture (not a real robot): three prismatic joints first (axes x,
     -y and the unaligned 0 0.6 0.8), then a continuous joint and a revolute
     joint about an unaligned axis. Single leaf, so `tip` may be omitted. -->
<robot name="gantry">
  <link name="frame"/>
  <link name="carriage_x"/>
  <link name="carriage_y"/>
  <link name="ram"/>
  <link name="head"/>
  <link name="wrist"/>
  <link name="tool"/>
  <joint name="px" type="prismatic">
    <parent link="frame"/><child link="carriage_x"/>
    <origin xyz="0.1 0.2 1.2" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="0" upper="1.5" effort="500" velocity="1"/>
  </joint>
  <joint name="py" type="prismatic">
    <parent link="carriage_x"/><child link="carriage_y"/>
    <origin xyz="0 0 -0.1" rpy="0 0 0.02"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-0.4" upper="0.8" effort="500" velocity="1"/>
  </joint>
  <joint name="pz" type="prismatic">
    <parent link="carriage_y"/><child link="ram"/>
    <origin xyz="0 0.05 -0.2" rpy="0.01 0 0"/>
    <axis xyz="0 0.6 0.8"/>
    <limit lower="-0.5" upper="0.1" effort="500" velocity="1"/>
  </joint>
  <joint name="rc" type="continuous">
    <parent link="ram"/><child link="head"/>
    <origin xyz="0 0 -0.3" rpy="3.141592653589793 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <joint name="ru" type="revolute">
    <parent link="head"/><child link="wrist"/>
    <origin xyz="0.05 0 0.1" rpy="0 0.4 0"/>
    <axis xyz="0.48 0.6 0.64"/>
    <limit lower="-2" upper="2" effort="50" velocity="2"/>
  </joint>
  <joint name="tool_joint" type="fixed">
    <parent link="wrist"/><child link="tool"/>
    <origin xyz="0 0 0.12" rpy="0 0 0"/>
  </joint>
</robot>
