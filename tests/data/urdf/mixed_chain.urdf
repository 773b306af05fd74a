<?xml version="1.0"?>
<!-- Test fixture (not a real robot): a chain that exercises every case the
     URDF reader must handle.
     - the URDF root `world` is not the chain's base: world -> stand (fixed)
       -> turntable (revolute) -> mount; tests use base="mount" and base="l2b"
     - a continuous joint (j1), a prismatic joint (j4)
     - axes +z, +y, -y, x and an unaligned one (0 0.6 0.8)
     - a fixed joint inside the chain (l2_to_l2b) and two fixed joints at the
       tip (flange_joint, tcp_joint)
     - side branches off the chain: a prismatic finger, a continuous cable
       guide and a fixed sensor frame
     - non-zero rpy on most joint origins, a revolute range wider than ±π -->
<robot name="mixed_chain">
  <link name="world"/>
  <link name="stand"/>
  <link name="mount"/>
  <link name="l1"/>
  <link name="l2"/>
  <link name="l2b"/>
  <link name="l3"/>
  <link name="l4"/>
  <link name="l5"/>
  <link name="l6"/>
  <link name="flange"/>
  <link name="tcp"/>
  <link name="finger"/>
  <link name="cable_guide"/>
  <link name="sensor"/>

  <joint name="world_to_stand" type="fixed">
    <parent link="world"/><child link="stand"/>
    <origin xyz="0.5 0.2 0.1" rpy="0 0 0.3"/>
  </joint>
  <joint name="turntable" type="revolute">
    <parent link="stand"/><child link="mount"/>
    <origin xyz="0 0 0.05" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.5" upper="1.5" effort="100" velocity="1"/>
  </joint>
  <joint name="j1" type="continuous">
    <parent link="mount"/><child link="l1"/>
    <origin xyz="0 0 0.3" rpy="0.01 -0.02 0.5"/>
    <axis xyz="0 0 1"/>
  </joint>
  <joint name="j2" type="revolute">
    <parent link="l1"/><child link="l2"/>
    <origin xyz="0.05 0 0.2" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.0" upper="2.0" effort="100" velocity="1"/>
  </joint>
  <joint name="l2_to_l2b" type="fixed">
    <parent link="l2"/><child link="l2b"/>
    <origin xyz="0 0 0.35" rpy="0.1 0 0"/>
  </joint>
  <joint name="j3" type="revolute">
    <parent link="l2b"/><child link="l3"/>
    <origin xyz="0.02 0 0.05" rpy="0 0.2 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.5" upper="1.0" effort="100" velocity="1"/>
  </joint>
  <joint name="j4" type="prismatic">
    <parent link="l3"/><child link="l4"/>
    <origin xyz="0.1 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.05" upper="0.2" effort="100" velocity="0.5"/>
  </joint>
  <joint name="j5" type="revolute">
    <parent link="l4"/><child link="l5"/>
    <origin xyz="0.2 0.01 0" rpy="0.3 -0.1 0.2"/>
    <axis xyz="0 0.6 0.8"/>
    <limit lower="-3.0" upper="3.0" effort="50" velocity="2"/>
  </joint>
  <joint name="j6" type="revolute">
    <parent link="l5"/><child link="l6"/>
    <origin xyz="0.08 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-6.0" upper="6.0" effort="20" velocity="3"/>
  </joint>
  <joint name="flange_joint" type="fixed">
    <parent link="l6"/><child link="flange"/>
    <origin xyz="0 0 0.02" rpy="0 1.5707963267948966 0"/>
  </joint>
  <joint name="tcp_joint" type="fixed">
    <parent link="flange"/><child link="tcp"/>
    <origin xyz="0.01 -0.02 0.15" rpy="0.05 0 -0.4"/>
  </joint>

  <!-- side branches, held at their neutral values -->
  <joint name="finger_joint" type="prismatic">
    <parent link="flange"/><child link="finger"/>
    <origin xyz="0 0.03 0.05" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0" upper="0.04" effort="20" velocity="0.2"/>
  </joint>
  <joint name="cable_joint" type="continuous">
    <parent link="l3"/><child link="cable_guide"/>
    <origin xyz="0 0.05 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <joint name="sensor_joint" type="fixed">
    <parent link="l4"/><child link="sensor"/>
    <origin xyz="0 0 0.04" rpy="0 0 1"/>
  </joint>
</robot>
