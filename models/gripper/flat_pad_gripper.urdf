<?xml version="1.0"?>
<!--
  Flat-pad parallel gripper (paper §V). Frame of gripper_base = the UR flange (tool0): z_B out of the flange.
  Tip frame "tip" = the action models' gripper frame G: x_G = z_B (approach, out of the fingers),
  y_G = y_B (closing direction, normal to the pads), z_G = -x_B (along the pad width).
  G sits at the finger tips, midway between the pads. Each finger joint q is the distance of its pad's inner
  face from the centre plane y_B = 0 (q = 0: closed). Pads: 17 mm along z_G, 6 mm thick along y_G,
  30 mm along the approach axis, ending at the tip plane x_G = 0. Finger effort limit 40 N.
-->
<robot name="flat_pad_gripper" xmlns:drake="http://drake.mit.edu">
  <link name="gripper_base">
    <inertial>
      <origin xyz="0 0 0.045" rpy="0 0 0"/>
      <mass value="0.9"/>
      <inertia ixx="0.0012" ixy="0" ixz="0" iyy="0.0008" iyz="0" izz="0.0009"/>
    </inertial>
    <visual name="housing">
      <origin xyz="0 0 0.045" rpy="0 0 0"/>
      <geometry><box size="0.05 0.11 0.09"/></geometry>
      <material name="housing_mat"><color rgba="0.25 0.25 0.25 1"/></material>
    </visual>
    <collision name="housing">
      <origin xyz="0 0 0.045" rpy="0 0 0"/>
      <geometry><box size="0.05 0.11 0.09"/></geometry>
    </collision>
  </link>
  <link name="left_finger">
    <inertial>
      <origin xyz="0 0.006 0.125" rpy="0 0 0"/>
      <mass value="0.05"/>
      <inertia ixx="1.2e-5" ixy="0" ixz="0" iyy="1.2e-5" iyz="0" izz="2e-6"/>
    </inertial>
    <visual name="left_stalk">
      <origin xyz="0 0.01 0.11" rpy="0 0 0"/>
      <geometry><box size="0.017 0.008 0.04"/></geometry>
      <material name="finger_mat"><color rgba="0.6 0.6 0.65 1"/></material>
    </visual>
    <visual name="left_pad">
      <origin xyz="0 0.003 0.135" rpy="0 0 0"/>
      <geometry><box size="0.017 0.006 0.03"/></geometry>
      <material name="pad_mat"><color rgba="0.9 0.5 0.1 1"/></material>
    </visual>
    <collision name="left_pad">
      <origin xyz="0 0.003 0.135" rpy="0 0 0"/>
      <geometry><box size="0.017 0.006 0.03"/></geometry>
      <drake:proximity_properties>
        <drake:compliant_hydroelastic/>
        <drake:hydroelastic_modulus value="1e7"/>
        <drake:mesh_resolution_hint value="0.01"/>
        <drake:hunt_crossley_dissipation value="5"/>
        <drake:mu_dynamic value="1.0"/>
        <drake:mu_static value="1.0"/>
      </drake:proximity_properties>
    </collision>
  </link>
  <link name="right_finger">
    <inertial>
      <origin xyz="0 -0.006 0.125" rpy="0 0 0"/>
      <mass value="0.05"/>
      <inertia ixx="1.2e-5" ixy="0" ixz="0" iyy="1.2e-5" iyz="0" izz="2e-6"/>
    </inertial>
    <visual name="right_stalk">
      <origin xyz="0 -0.01 0.11" rpy="0 0 0"/>
      <geometry><box size="0.017 0.008 0.04"/></geometry>
      <material name="finger_mat"><color rgba="0.6 0.6 0.65 1"/></material>
    </visual>
    <visual name="right_pad">
      <origin xyz="0 -0.003 0.135" rpy="0 0 0"/>
      <geometry><box size="0.017 0.006 0.03"/></geometry>
      <material name="pad_mat"><color rgba="0.9 0.5 0.1 1"/></material>
    </visual>
    <collision name="right_pad">
      <origin xyz="0 -0.003 0.135" rpy="0 0 0"/>
      <geometry><box size="0.017 0.006 0.03"/></geometry>
      <drake:proximity_properties>
        <drake:compliant_hydroelastic/>
        <drake:hydroelastic_modulus value="1e7"/>
        <drake:mesh_resolution_hint value="0.01"/>
        <drake:hunt_crossley_dissipation value="5"/>
        <drake:mu_dynamic value="1.0"/>
        <drake:mu_static value="1.0"/>
      </drake:proximity_properties>
    </collision>
  </link>
  <joint name="left_finger_joint" type="prismatic">
    <parent link="gripper_base"/>
    <child link="left_finger"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0" upper="0.045" effort="40" velocity="0.2"/>
  </joint>
  <joint name="right_finger_joint" type="prismatic">
    <parent link="gripper_base"/>
    <child link="right_finger"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0" upper="0.045" effort="40" velocity="0.2"/>
  </joint>
  <transmission name="left_finger_trans">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="left_finger_joint"><hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface></joint>
    <actuator name="left_finger_motor"><mechanicalReduction>1</mechanicalReduction></actuator>
  </transmission>
  <transmission name="right_finger_trans">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="right_finger_joint"><hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface></joint>
    <actuator name="right_finger_motor"><mechanicalReduction>1</mechanicalReduction></actuator>
  </transmission>
  <frame name="tip" link="gripper_base" xyz="0 0 0.15" rpy="0 -1.5707963267948966 0"/>
</robot>
