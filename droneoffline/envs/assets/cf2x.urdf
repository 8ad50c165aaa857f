<?xml version="1.0"?>
<!-- Crazyflie 2.x in the "X" configuration, written for droneoffline from the CF2X
     constants (mass 0.027 kg, inertia 1.4e-5 / 1.4e-5 / 2.17e-5 kg m^2, collision cylinder
     r 0.06 m, h 0.025 m, rotors at (+-0.028, +-0.028, 0)). Rotor forces are applied by the
     environment, not by joints; the rotor discs are visual only. -->
<robot name="cf2x">
  <link name="body">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.027"/>
      <inertia ixx="1.4e-5" ixy="0" ixz="0" iyy="1.4e-5" iyz="0" izz="2.17e-5"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.03 0.03 0.012"/></geometry>
      <material name="body_grey"><color rgba="0.25 0.25 0.28 1"/></material>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0.785398"/>
      <geometry><box size="0.0794 0.006 0.004"/></geometry>
      <material name="arm_black"><color rgba="0.1 0.1 0.1 1"/></material>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 -0.785398"/>
      <geometry><box size="0.0794 0.006 0.004"/></geometry>
      <material name="arm_black"/>
    </visual>
    <visual>
      <origin xyz="0.028 0.028 0.006" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0231348" length="0.002"/></geometry>
      <material name="prop_red"><color rgba="0.85 0.15 0.15 0.9"/></material>
    </visual>
    <visual>
      <origin xyz="-0.028 0.028 0.006" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0231348" length="0.002"/></geometry>
      <material name="prop_blue"><color rgba="0.15 0.3 0.85 0.9"/></material>
    </visual>
    <visual>
      <origin xyz="-0.028 -0.028 0.006" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0231348" length="0.002"/></geometry>
      <material name="prop_blue"/>
    </visual>
    <visual>
      <origin xyz="0.028 -0.028 0.006" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0231348" length="0.002"/></geometry>
      <material name="prop_red"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.025"/></geometry>
    </collision>
  </link>
</robot>
