<?xml version="1.0"?>
<!--
  The plant of Wang, Zheng, Zhang (Actuators 2025, 14(3), 157), Section 4:
  I theta'' + d theta' + M g l cos(theta) + tau_d = tau,
  a uniform rod of mass M = 1 kg and length 2l = 0.5 m on a revolute joint at
  one end; theta = 0 is horizontal, positive upwards; d = 2 N.m.s/rad.
  Inertia about the joint: I = 4/3 M l^2 = 0.083333 kg.m^2
  (about the centre: M (2l)^2 / 12 = 0.0208333 kg.m^2).
  The joint axis is -y so that the centre of mass rises as theta grows, which
  makes Pinocchio's generalized gravity +M g l cos(theta).
-->
<robot name="single_link">
  <link name="base"/>
  <link name="rod">
    <inertial>
      <origin xyz="0.25 0 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.0" ixy="0" ixz="0" iyy="0.0208333333333333" iyz="0" izz="0.0208333333333333"/>
    </inertial>
    <visual>
      <origin xyz="0.25 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.015" length="0.5"/></geometry>
    </visual>
    <collision>
      <origin xyz="0.25 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.015" length="0.5"/></geometry>
    </collision>
  </link>
  <link name="tip"/>
  <joint name="theta" type="revolute">
    <parent link="base"/>
    <child link="rod"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-3.14159" upper="3.14159" effort="50" velocity="30"/>
    <dynamics damping="2.0" friction="0.0"/>
  </joint>
  <joint name="tip_fixed" type="fixed">
    <parent link="rod"/>
    <child link="tip"/>
    <origin xyz="0.5 0 0" rpy="0 0 0"/>
  </joint>
</robot>
