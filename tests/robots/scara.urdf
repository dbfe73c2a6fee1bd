<?xml version="1.0"?>
<!-- A 4-axis SCARA (revolute, revolute, prismatic vertical, revolute) written for modelgen's tests:
     the chain of tests/robots/scara.toml, and Pinocchio's independent model of it. -->
<robot name="scara">
  <link name="base"/>
  <joint name="j1" type="revolute">
    <parent link="base"/>
    <child link="upper_arm"/>
    <origin xyz="0 0 0.4" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.5" upper="2.5" effort="100" velocity="3"/>
  </joint>
  <link name="upper_arm">
    <inertial>
      <origin xyz="0.175 0 0" rpy="0 0 0"/>
      <mass value="4.0"/>
      <inertia ixx="0.005" ixy="0" ixz="0" iyy="0.045" iyz="0" izz="0.045"/>
    </inertial>
  </link>
  <joint name="j2" type="revolute">
    <parent link="upper_arm"/>
    <child link="forearm"/>
    <origin xyz="0.35 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.6" upper="2.6" effort="60" velocity="4"/>
  </joint>
  <link name="forearm">
    <inertial>
      <origin xyz="0.15 0.01 0" rpy="0 0 0"/>
      <mass value="2.5"/>
      <inertia ixx="0.003" ixy="0.0002" ixz="0" iyy="0.02" iyz="0" izz="0.02"/>
    </inertial>
  </link>
  <joint name="z" type="prismatic">
    <parent link="forearm"/>
    <child link="quill"/>
    <origin xyz="0.3 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="0" upper="0.2" effort="200" velocity="0.5"/>
  </joint>
  <link name="quill">
    <inertial>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.004" ixy="0" ixz="0" iyy="0.004" iyz="0" izz="0.0005"/>
    </inertial>
  </link>
  <joint name="roll" type="revolute">
    <parent link="quill"/>
    <child link="tool"/>
    <origin xyz="0 0 -0.25" rpy="0 0 0.3"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="5" velocity="6"/>
  </joint>
  <link name="tool">
    <inertial>
      <origin xyz="0.01 0 -0.02" rpy="0 0 0"/>
      <mass value="0.3"/>
      <inertia ixx="0.0002" ixy="0" ixz="0" iyy="0.0002" iyz="0" izz="0.0001"/>
    </inertial>
  </link>
</robot>
