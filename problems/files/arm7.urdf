<?xml version="1.0"?>
<!-- A 7-joint arm of a common collaborative robot's proportions, built of primitives, with a
     two-finger gripper (finger_joint2 mimics finger_joint1): redplan's own robot file. -->
<robot name="arm7">
  <link name="base_link"><inertial><origin xyz="0 0 0.05"/><mass value="5"/><inertia ixx="0.05" iyy="0.05" izz="0.05" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 0.05"/><geometry><cylinder radius="0.1" length="0.1"/></geometry></collision></link>
  <link name="link1"><inertial><origin xyz="0 0 0.1013"/><mass value="4.0"/><inertia ixx="0.0237" iyy="0.0237" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 0.1013"/><geometry><cylinder radius="0.065" length="0.2025"/></geometry></collision></link>
  <joint name="joint1" type="revolute"><parent link="base_link"/><child link="link1"/><origin xyz="0 0 0.1575"/><axis xyz="0 0 1"/>
    <limit lower="-2.97" upper="2.97" effort="320" velocity="1.71"/><safety_controller soft_lower_limit="-2.920" soft_upper_limit="2.920" k_position="100" k_velocity="10"/></joint>
  <link name="link2"><inertial><origin xyz="0 0 0.1022"/><mass value="4.0"/><inertia ixx="0.0239" iyy="0.0239" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 0.1022"/><geometry><cylinder radius="0.065" length="0.2045"/></geometry></collision></link>
  <joint name="joint2" type="revolute"><parent link="link1"/><child link="link2"/><origin xyz="0 0 0.2025"/><axis xyz="0 1 0"/>
    <limit lower="-2.09" upper="2.09" effort="320" velocity="1.71"/><safety_controller soft_lower_limit="-2.040" soft_upper_limit="2.040" k_position="100" k_velocity="10"/></joint>
  <link name="link3"><inertial><origin xyz="0 0 0.1077"/><mass value="3.0"/><inertia ixx="0.0216" iyy="0.0216" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 0.1077"/><geometry><cylinder radius="0.065" length="0.2155"/></geometry></collision></link>
  <joint name="joint3" type="revolute"><parent link="link2"/><child link="link3"/><origin xyz="0 0 0.2045"/><axis xyz="0 0 1"/>
    <limit lower="-2.97" upper="2.97" effort="176" velocity="1.75"/><safety_controller soft_lower_limit="-2.920" soft_upper_limit="2.920" k_position="100" k_velocity="10"/></joint>
  <link name="link4"><inertial><origin xyz="0 0 0.0922"/><mass value="2.7"/><inertia ixx="0.0177" iyy="0.0177" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 0.0922"/><geometry><cylinder radius="0.065" length="0.1845"/></geometry></collision></link>
  <joint name="joint4" type="revolute"><parent link="link3"/><child link="link4"/><origin xyz="0 0 0.2155"/><axis xyz="0 -1 0"/>
    <limit lower="-2.09" upper="2.09" effort="176" velocity="2.27"/><safety_controller soft_lower_limit="-2.040" soft_upper_limit="2.040" k_position="100" k_velocity="10"/></joint>
  <link name="link5"><inertial><origin xyz="0 0 0.1077"/><mass value="1.7"/><inertia ixx="0.0166" iyy="0.0166" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 0.1077"/><geometry><cylinder radius="0.065" length="0.2155"/></geometry></collision></link>
  <joint name="joint5" type="revolute"><parent link="link4"/><child link="link5"/><origin xyz="0 0 0.1845"/><axis xyz="0 0 1"/>
    <limit lower="-2.97" upper="2.97" effort="110" velocity="2.44"/><safety_controller soft_lower_limit="-2.920" soft_upper_limit="2.920" k_position="100" k_velocity="10"/></joint>
  <link name="link6"><inertial><origin xyz="0 0 0.0405"/><mass value="1.8"/><inertia ixx="0.0110" iyy="0.0110" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 0.0405"/><geometry><cylinder radius="0.05" length="0.0810"/></geometry></collision></link>
  <joint name="joint6" type="revolute"><parent link="link5"/><child link="link6"/><origin xyz="0 0 0.2155"/><axis xyz="0 1 0"/>
    <limit lower="-2.09" upper="2.09" effort="40" velocity="3.14"/><safety_controller soft_lower_limit="-2.040" soft_upper_limit="2.040" k_position="100" k_velocity="10"/></joint>
  <link name="link7"><inertial><origin xyz="0 0 0.0405"/><mass value="0.3"/><inertia ixx="0.0102" iyy="0.0102" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 0.0405"/><geometry><cylinder radius="0.05" length="0.0810"/></geometry></collision></link>
  <joint name="joint7" type="revolute"><parent link="link6"/><child link="link7"/><origin xyz="0 0 0.0810"/><axis xyz="0 0 1"/>
    <limit lower="-3.05" upper="3.05" effort="40" velocity="3.14"/><safety_controller soft_lower_limit="-3.000" soft_upper_limit="3.000" k_position="100" k_velocity="10"/></joint>
  <link name="hand"><inertial><origin xyz="0 0 0.03"/><mass value="0.7"/><inertia ixx="0.002" iyy="0.002" izz="0.002" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 0.03"/><geometry><box size="0.08 0.16 0.06"/></geometry></collision></link>
  <joint name="hand_joint" type="fixed"><parent link="link7"/><child link="hand"/><origin xyz="0 0 0.081"/></joint>
  <link name="finger1"><inertial><origin xyz="0 0 0.025"/><mass value="0.05"/><inertia ixx="1e-5" iyy="1e-5" izz="1e-5" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 0.025"/><geometry><box size="0.02 0.02 0.05"/></geometry></collision></link>
  <joint name="finger_joint1" type="prismatic"><parent link="hand"/><child link="finger1"/><origin xyz="0 0 0.06"/><axis xyz="0 1 0"/>
    <limit lower="0" upper="0.04" effort="20" velocity="0.2"/></joint>
  <link name="finger2"><inertial><origin xyz="0 0 0.025"/><mass value="0.05"/><inertia ixx="1e-5" iyy="1e-5" izz="1e-5" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 0.025"/><geometry><box size="0.02 0.02 0.05"/></geometry></collision></link>
  <joint name="finger_joint2" type="prismatic"><parent link="hand"/><child link="finger2"/><origin xyz="0 0 0.06"/><axis xyz="0 -1 0"/>
    <limit lower="0" upper="0.04" effort="20" velocity="0.2"/><mimic joint="finger_joint1"/></joint>
</robot>
