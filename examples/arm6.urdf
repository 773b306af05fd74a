<?xml version="1.0"?>
<!-- arm6: a generic 6-axis industrial arm of about 1 m reach (not a real
     product). Shoulder 450 mm above the mounting face, upper arm 455 mm,
     forearm 35 mm offset + 420 mm to the wrist centre, 80 mm wrist to the
     axis-6 flange; joint axes z, y, -y, x, y, x as in ROS-Industrial
     descriptions (all link frames aligned with the base at q = 0).
     Masses and inertias are rough solid-body estimates (each link
     approximated by a box or cylinder), good enough for gravity torques.
     tool0 sits on fixed joints after joint_6 with z along the flange
     normal; use tip="tool0". Limits in rad, rad/s and N m. -->
<robot name="arm6">
  <link name="base_link">
    <!-- cast pedestal, Ø260 × 220 mm -->
    <inertial>
      <origin xyz="0 0 0.11" rpy="0 0 0"/>
      <mass value="14"/>
      <inertia ixx="0.1156" ixy="0" ixz="0" iyy="0.1156" iyz="0" izz="0.1183"/>
    </inertial>
  </link>
  <link name="link_1">
    <!-- turret carrying the shoulder drive -->
    <inertial>
      <origin xyz="0.02 0 0.05" rpy="0 0 0"/>
      <mass value="11"/>
      <inertia ixx="0.08103" ixy="0" ixz="0" iyy="0.09863" iyz="0" izz="0.1063"/>
    </inertial>
  </link>
  <link name="link_2">
    <!-- upper arm, 455 mm between axes 2 and 3 -->
    <inertial>
      <origin xyz="0 -0.01 0.2275" rpy="0 0 0"/>
      <mass value="8.5"/>
      <inertia ixx="0.2282" ixy="0" ixz="0" iyy="0.2245" iyz="0" izz="0.02408"/>
    </inertial>
  </link>
  <link name="link_3">
    <!-- elbow housing with the wrist motors -->
    <inertial>
      <origin xyz="0.05 0 0.035" rpy="0 0 0"/>
      <mass value="4.5"/>
      <inertia ixx="0.0147" ixy="0" ixz="0" iyy="0.0255" iyz="0" izz="0.0255"/>
    </inertial>
  </link>
  <link name="link_4">
    <!-- forearm tube, 320 mm to the wrist centre -->
    <inertial>
      <origin xyz="0.18 0 0" rpy="0 0 0"/>
      <mass value="2.6"/>
      <inertia ixx="0.00325" ixy="0" ixz="0" iyy="0.02381" iyz="0" izz="0.02381"/>
    </inertial>
  </link>
  <link name="link_5">
    <!-- wrist -->
    <inertial>
      <origin xyz="0.04 0 0" rpy="0 0 0"/>
      <mass value="1.1"/>
      <inertia ixx="0.001173" ixy="0" ixz="0" iyy="0.001503" iyz="0" izz="0.001503"/>
    </inertial>
  </link>
  <link name="link_6">
    <!-- output shaft of axis 6 -->
    <inertial>
      <origin xyz="0.004 0 0" rpy="0 0 0"/>
      <mass value="0.25"/>
      <inertia ixx="0.000128" ixy="0" ixz="0" iyy="6.608e-05" iyz="0" izz="6.608e-05"/>
    </inertial>
  </link>
  <link name="flange">
    <!-- ISO 9409-1-50-4-M6 adapter plate -->
    <inertial>
      <origin xyz="0.004 0 0" rpy="0 0 0"/>
      <mass value="0.15"/>
      <inertia ixx="7.442e-05" ixy="0" ixz="0" iyy="3.801e-05" iyz="0" izz="3.801e-05"/>
    </inertial>
  </link>
  <link name="tool0">
    <!-- tool frame: a token inertial only -->
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.001"/>
      <inertia ixx="1e-08" ixy="0" ixz="0" iyy="1e-08" iyz="0" izz="1e-08"/>
    </inertial>
  </link>
  <joint name="joint_1" type="revolute">
    <parent link="base_link"/>
    <child link="link_1"/>
    <origin xyz="0 0 0.330" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.967" upper="2.967" effort="330" velocity="2.618"/>
  </joint>
  <joint name="joint_2" type="revolute">
    <parent link="link_1"/>
    <child link="link_2"/>
    <origin xyz="0.050 0 0.120" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.745" upper="2.356" effort="330" velocity="2.618"/>
  </joint>
  <joint name="joint_3" type="revolute">
    <parent link="link_2"/>
    <child link="link_3"/>
    <origin xyz="0 0 0.455" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.618" upper="1.222" effort="160" velocity="3.054"/>
  </joint>
  <joint name="joint_4" type="revolute">
    <parent link="link_3"/>
    <child link="link_4"/>
    <origin xyz="0.100 0 0.035" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-3.316" upper="3.316" effort="40" velocity="5.76"/>
  </joint>
  <joint name="joint_5" type="revolute">
    <parent link="link_4"/>
    <child link="link_5"/>
    <origin xyz="0.320 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.094" upper="2.094" effort="40" velocity="5.76"/>
  </joint>
  <joint name="joint_6" type="revolute">
    <parent link="link_5"/>
    <child link="link_6"/>
    <origin xyz="0.080 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-6.109" upper="6.109" effort="20" velocity="7.33"/>
  </joint>
  <joint name="joint_6-flange" type="fixed">
    <parent link="link_6"/>
    <child link="flange"/>
    <origin xyz="0.010 0 0" rpy="0 0 0"/>
  </joint>
  <joint name="flange-tool0" type="fixed">
    <parent link="flange"/>
    <child link="tool0"/>
    <origin xyz="0.008 0 0" rpy="0 1.5707963267948966 0"/>
  </joint>
</robot>
