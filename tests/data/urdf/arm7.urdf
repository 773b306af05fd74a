<?xml version="1.0"?>
<!-- Test fixture: a 7-joint arm with the published kinematics of the Franka
     Emika Panda (modified DH table in Franka's "Robot and interface
     specifications": a = [0, 0, 0, 0.0825, -0.0825, 0, 0.088],
     d = [0.333, 0, 0.316, 0, 0.384, 0, 0], alpha = [0, -pi/2, pi/2, pi/2,
     -pi/2, pi/2, pi/2], flange d = 0.107), written in the joint-origin
     style of franka_description. Fixed flange and hand after the last
     joint; two prismatic fingers (the second a mimic joint) off the chain.
     Inertials are omitted: only kinematics is tested with this file. -->
<robot name="arm7">
  <link name="arm7_link0"/>
  <link name="arm7_link1"/>
  <link name="arm7_link2"/>
  <link name="arm7_link3"/>
  <link name="arm7_link4"/>
  <link name="arm7_link5"/>
  <link name="arm7_link6"/>
  <link name="arm7_link7"/>
  <link name="arm7_link8"/>
  <link name="arm7_hand"/>
  <link name="arm7_hand_tcp"/>
  <link name="arm7_leftfinger"/>
  <link name="arm7_rightfinger"/>
  <joint name="arm7_joint1" type="revolute">
    <parent link="arm7_link0"/><child link="arm7_link1"/>
    <origin xyz="0 0 0.333" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="87" velocity="2.175"/>
  </joint>
  <joint name="arm7_joint2" type="revolute">
    <parent link="arm7_link1"/><child link="arm7_link2"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.7628" upper="1.7628" effort="87" velocity="2.175"/>
  </joint>
  <joint name="arm7_joint3" type="revolute">
    <parent link="arm7_link2"/><child link="arm7_link3"/>
    <origin xyz="0 -0.316 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="87" velocity="2.175"/>
  </joint>
  <joint name="arm7_joint4" type="revolute">
    <parent link="arm7_link3"/><child link="arm7_link4"/>
    <origin xyz="0.0825 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.0718" upper="-0.0698" effort="87" velocity="2.175"/>
  </joint>
  <joint name="arm7_joint5" type="revolute">
    <parent link="arm7_link4"/><child link="arm7_link5"/>
    <origin xyz="-0.0825 0.384 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="87" velocity="2.175"/>
  </joint>
  <joint name="arm7_joint6" type="revolute">
    <parent link="arm7_link5"/><child link="arm7_link6"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.0175" upper="3.7525" effort="87" velocity="2.175"/>
  </joint>
  <joint name="arm7_joint7" type="revolute">
    <parent link="arm7_link6"/><child link="arm7_link7"/>
    <origin xyz="0.088 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="87" velocity="2.175"/>
  </joint>
  <joint name="arm7_joint8" type="fixed">
    <parent link="arm7_link7"/><child link="arm7_link8"/>
    <origin xyz="0 0 0.107" rpy="0 0 0"/>
  </joint>
  <joint name="arm7_hand_joint" type="fixed">
    <parent link="arm7_link8"/><child link="arm7_hand"/>
    <origin xyz="0 0 0" rpy="0 0 -0.7853981633974483"/>
  </joint>
  <joint name="arm7_hand_tcp_joint" type="fixed">
    <parent link="arm7_hand"/><child link="arm7_hand_tcp"/>
    <origin xyz="0 0 0.1034" rpy="0 0 0"/>
  </joint>
  <joint name="arm7_finger_joint1" type="prismatic">
    <parent link="arm7_hand"/><child link="arm7_leftfinger"/>
    <origin xyz="0 0 0.0584" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.0" upper="0.04" effort="100" velocity="0.2"/>
  </joint>
  <joint name="arm7_finger_joint2" type="prismatic">
    <parent link="arm7_hand"/><child link="arm7_rightfinger"/>
    <origin xyz="0 0 0.0584" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0.0" upper="0.04" effort="100" velocity="0.2"/>
    <mimic joint="arm7_finger_joint1"/>
  </joint>
</robot>
