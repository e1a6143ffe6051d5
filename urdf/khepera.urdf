<?xml version="1.0"?>
<!--
  Khepera I, basic configuration (SPEC §1). Lengths in metres, masses in kg.
  Base frame: on the floor, midway between the wheel contact points; x forward, y left, z up.
  Body: cylinder 55 mm diameter, 30 mm tall, 3 mm above the floor.
  Wheels: 15 mm diameter, 53 mm apart (contact points), continuous joints about +y
  (a positive joint velocity drives the robot forward). Their collision shape is a sphere of
  the wheel's radius: it touches the floor in exactly one point in the wheel's plane, so the
  rolling radius and the axle length are exact (a cylinder is meshed by the URDF loader and
  rolls on a rim edge with a 1 mm collision margin).
  Passive support: two 3 mm low-friction spheres 20 mm in front of and behind the axle.
  khepera.sim rewrites body_radius, wheel radius and wheel separation from RobotParams
  (the handicap knobs) before loading; the numbers below are the nominal robot.

  IR sensors (not links: rays are cast by khepera.sensors at z = 0.018 m), numbered clockwise
  from the left, x, y in mm, heading in degrees (khepera.params.IR_POSITIONS / IR_HEADINGS):
    0: ( 9.5,  23.0)   90      1: (18.0,  17.5)   45      2: (24.5,   5.5)    0
    3: (24.5,  -5.5)    0      4: (18.0, -17.5)  -45      5: ( 9.5, -23.0)  -90
    6: (-23.0, -9.5)  180      7: (-23.0,  9.5)  180
-->
<robot name="khepera">
  <material name="body"><color rgba="0.15 0.35 0.8 1"/></material>
  <material name="wheel"><color rgba="0.1 0.1 0.1 1"/></material>
  <material name="marker"><color rgba="0.95 0.95 0.95 1"/></material>

  <link name="base">
    <inertial>
      <origin xyz="0 0 0.012"/>
      <mass value="0.07"/>
      <inertia ixx="2.3e-5" iyy="2.3e-5" izz="2.6e-5" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.018"/>
      <geometry><cylinder radius="0.0275" length="0.03"/></geometry>
      <material name="body"/>
    </visual>
    <visual>
      <origin xyz="0.014 0 0.0335"/>
      <geometry><box size="0.02 0.006 0.001"/></geometry>
      <material name="marker"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.018"/>
      <geometry><cylinder radius="0.0275" length="0.03"/></geometry>
    </collision>
  </link>

  <link name="left_wheel">
    <inertial>
      <mass value="0.003"/>
      <inertia ixx="5e-8" iyy="8.5e-8" izz="5e-8" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <visual>
      <origin rpy="1.5707963 0 0"/>
      <geometry><cylinder radius="0.0075" length="0.002"/></geometry>
      <material name="wheel"/>
    </visual>
    <collision>
      <geometry><sphere radius="0.0075"/></geometry>
    </collision>
  </link>
  <joint name="left_wheel_joint" type="continuous">
    <parent link="base"/>
    <child link="left_wheel"/>
    <origin xyz="0 0.0265 0.0075"/>
    <axis xyz="0 1 0"/>
  </joint>

  <link name="right_wheel">
    <inertial>
      <mass value="0.003"/>
      <inertia ixx="5e-8" iyy="8.5e-8" izz="5e-8" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <visual>
      <origin rpy="1.5707963 0 0"/>
      <geometry><cylinder radius="0.0075" length="0.002"/></geometry>
      <material name="wheel"/>
    </visual>
    <collision>
      <geometry><sphere radius="0.0075"/></geometry>
    </collision>
  </link>
  <joint name="right_wheel_joint" type="continuous">
    <parent link="base"/>
    <child link="right_wheel"/>
    <origin xyz="0 -0.0265 0.0075"/>
    <axis xyz="0 1 0"/>
  </joint>

  <link name="front_support">
    <inertial>
      <mass value="0.001"/>
      <inertia ixx="1e-9" iyy="1e-9" izz="1e-9" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <collision>
      <geometry><sphere radius="0.003"/></geometry>
    </collision>
  </link>
  <joint name="front_support_joint" type="fixed">
    <parent link="base"/>
    <child link="front_support"/>
    <origin xyz="0.02 0 0.003"/>
  </joint>

  <link name="back_support">
    <inertial>
      <mass value="0.001"/>
      <inertia ixx="1e-9" iyy="1e-9" izz="1e-9" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <collision>
      <geometry><sphere radius="0.003"/></geometry>
    </collision>
  </link>
  <joint name="back_support_joint" type="fixed">
    <parent link="base"/>
    <child link="back_support"/>
    <origin xyz="-0.02 0 0.003"/>
  </joint>
</robot>
