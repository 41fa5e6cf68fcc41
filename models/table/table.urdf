<?xml version="1.0"?>
<!-- Work table: a 1.2 m x 0.8 m x 0.05 m top whose upper surface is the plane z = 0 of its frame
     (the support plane of the action models). Compliant hydroelastic, 1e7 Pa, mu 1.0. -->
<robot name="table" xmlns:drake="http://drake.mit.edu">
  <link name="table_top">
    <inertial>
      <origin xyz="0 0 -0.025" rpy="0 0 0"/>
      <mass value="20"/>
      <inertia ixx="1.07" ixy="0" ixz="0" iyy="2.4" iyz="0" izz="3.47"/>
    </inertial>
    <visual name="top">
      <origin xyz="0 0 -0.025" rpy="0 0 0"/>
      <geometry><box size="1.2 0.8 0.05"/></geometry>
      <material name="table_mat"><color rgba="0.75 0.65 0.5 1"/></material>
    </visual>
    <collision name="top">
      <origin xyz="0 0 -0.025" rpy="0 0 0"/>
      <geometry><box size="1.2 0.8 0.05"/></geometry>
      <drake:proximity_properties>
        <drake:compliant_hydroelastic/>
        <drake:hydroelastic_modulus value="1e7"/>
        <drake:mesh_resolution_hint value="0.05"/>
        <drake:hunt_crossley_dissipation value="5"/>
        <drake:mu_dynamic value="1.0"/>
        <drake:mu_static value="1.0"/>
      </drake:proximity_properties>
    </collision>
  </link>
</robot>
