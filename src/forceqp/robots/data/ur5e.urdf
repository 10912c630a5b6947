<?xml version="1.0"?>
<!--
  Universal Robots UR5e, 6 joints, flange frame tool0 (written for forceqp).

  Sources:
  - Kinematics: Universal Robots, "DH parameters for calculations of kinematics and dynamics"
    (UR support article, UR5e row): standard D-H with d = [0.1625, 0, 0, 0.1333, 0.0997,
    0.0996] m, a = [0, -0.425, -0.3922, 0, 0, 0] m, alpha = [pi/2, 0, 0, pi/2, -pi/2, 0];
    joint i+1 is placed at Tz(d_i) Tx(a_i) Rx(alpha_i) in the frame of joint i, tool0 at Tz(d_6).
  - Limits: UR5e technical specifications: every joint +-360 deg, 180 deg/s.
  - Inertial parameters, same UR article: masses [3.761, 8.058, 2.846, 1.37, 1.3, 0.365] kg and
    centres of mass [0, -0.02561, 0.00193], [0.2125, 0, 0.11336], [0.15, 0, 0.0265],
    [0, -0.0018, 0.01634], [0, 0.0018, 0.01634], [0, 0, -0.001159] m in the D-H link frames;
    UR publishes no inertia tensors: the diagonal inertias below are estimates (cylinders).
  Collision: one cylinder per link.
-->
<robot name="ur5e">
  <link name="base_link">
    <collision><origin xyz="0 0 0.04"/><geometry><cylinder radius="0.075" length="0.08"/></geometry></collision>
  </link>
  <link name="link1">
    <inertial><origin xyz="0 -0.02561 0.00193"/><mass value="3.761"/><inertia ixx="0.0103" ixy="0" ixz="0" iyy="0.0103" iyz="0" izz="0.0067"/></inertial>
    <collision><origin xyz="0 0 0"/><geometry><cylinder radius="0.075" length="0.15"/></geometry></collision>
  </link>
  <link name="link2">
    <inertial><origin xyz="0.2125 0 0.11336"/><mass value="8.058"/><inertia ixx="0.0151" ixy="0" ixz="0" iyy="0.1336" iyz="0" izz="0.1336"/></inertial>
    <collision><origin xyz="-0.2125 0 0.138" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="0.06" length="0.425"/></geometry></collision>
  </link>
  <link name="link3">
    <inertial><origin xyz="0.15 0 0.0265"/><mass value="2.846"/><inertia ixx="0.0041" ixy="0" ixz="0" iyy="0.0385" iyz="0" izz="0.0385"/></inertial>
    <collision><origin xyz="-0.196 0 0.007" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="0.05" length="0.392"/></geometry></collision>
  </link>
  <link name="link4">
    <inertial><origin xyz="0 -0.0018 0.01634"/><mass value="1.37"/><inertia ixx="0.0021" ixy="0" ixz="0" iyy="0.0021" iyz="0" izz="0.0011"/></inertial>
    <collision><origin xyz="0 0 0"/><geometry><cylinder radius="0.045" length="0.12"/></geometry></collision>
  </link>
  <link name="link5">
    <inertial><origin xyz="0 0.0018 0.01634"/><mass value="1.3"/><inertia ixx="0.0020" ixy="0" ixz="0" iyy="0.0020" iyz="0" izz="0.0011"/></inertial>
    <collision><origin xyz="0 0 0"/><geometry><cylinder radius="0.045" length="0.12"/></geometry></collision>
  </link>
  <link name="link6">
    <inertial><origin xyz="0 0 -0.001159"/><mass value="0.365"/><inertia ixx="0.0002" ixy="0" ixz="0" iyy="0.0002" iyz="0" izz="0.0003"/></inertial>
    <collision><origin xyz="0 0 -0.02"/><geometry><cylinder radius="0.045" length="0.04"/></geometry></collision>
  </link>
  <link name="tool0"/>

  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="base_link"/><child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150" velocity="3.141592653589793"/>
  </joint>
  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="link1"/><child link="link2"/>
    <origin xyz="0 0 0.1625" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150" velocity="3.141592653589793"/>
  </joint>
  <joint name="elbow_joint" type="revolute">
    <parent link="link2"/><child link="link3"/>
    <origin xyz="-0.425 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150" velocity="3.141592653589793"/>
  </joint>
  <joint name="wrist_1_joint" type="revolute">
    <parent link="link3"/><child link="link4"/>
    <origin xyz="-0.3922 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28" velocity="3.141592653589793"/>
  </joint>
  <joint name="wrist_2_joint" type="revolute">
    <parent link="link4"/><child link="link5"/>
    <origin xyz="0 0 0.1333" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28" velocity="3.141592653589793"/>
  </joint>
  <joint name="wrist_3_joint" type="revolute">
    <parent link="link5"/><child link="link6"/>
    <origin xyz="0 0 0.0997" rpy="-1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28" velocity="3.141592653589793"/>
  </joint>
  <joint name="tool0_joint" type="fixed">
    <parent link="link6"/><child link="tool0"/>
    <origin xyz="0 0 0.0996" rpy="0 0 0"/>
  </joint>
</robot>
