<?xml version="1.0"?>
<!--
  Franka Emika Panda, 7 arm joints, flange, hand frame and TCP; no fingers (written for forceqp).

  Sources:
  - Kinematics: Franka Emika, "Robot and interface specifications" (FCI documentation), the
    modified D-H parameters: a = [0, 0, 0, 0.0825, -0.0825, 0, 0.088], d = [0.333, 0, 0.316,
    0, 0.384, 0, 0], alpha = [0, -pi/2, pi/2, pi/2, -pi/2, pi/2, pi/2], flange d = 0.107;
    the hand is turned -pi/4 about the flange z axis, the TCP 0.1034 m along it.
  - Joint limits (same document): q_max = [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525,
    2.8973], q_min = [-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973] rad;
    velocity limits 2.1750 (A1-A4) and 2.6100 (A5-A7) rad/s; acceleration limits (URDF has no
    tag for them: forceqp.robots.registry carries them) ddq_max = [15, 7.5, 10, 12.5, 15, 20,
    20] rad/s^2.
  - Inertial parameters: Franka publishes none; masses and centres of mass of the links are the
    identified values of C. Gaz, M. Cognetti, A. Oliva, P. Robuffo Giordano, A. De Luca,
    "Dynamic identification of the Franka Emika Panda robot with retrieval of feasible
    parameters using penalty-based optimization", IEEE RA-L 4(4), 2019; the inertias are their
    diagonal entries. The hand: 0.73 kg (Franka Hand data sheet).
  Collision: one cylinder per link.
-->
<robot name="panda">
  <link name="panda_link0">
    <inertial><origin xyz="-0.041018 -0.00014 0.049974"/><mass value="0.629769"/><inertia ixx="0.00315" ixy="0" ixz="0" iyy="0.00388" iyz="0" izz="0.004285"/></inertial>
    <collision><origin xyz="0 0 0.07"/><geometry><cylinder radius="0.09" length="0.14"/></geometry></collision>
  </link>
  <link name="panda_link1">
    <inertial><origin xyz="0.003875 0.002081 -0.04762"/><mass value="4.970684"/><inertia ixx="0.70337" ixy="0" ixz="0" iyy="0.70661" iyz="0" izz="0.009117"/></inertial>
    <collision><origin xyz="0 0 -0.1"/><geometry><cylinder radius="0.07" length="0.2"/></geometry></collision>
  </link>
  <link name="panda_link2">
    <inertial><origin xyz="-0.003141 -0.02872 0.003495"/><mass value="0.646926"/><inertia ixx="0.007962" ixy="0" ixz="0" iyy="0.02811" iyz="0" izz="0.025995"/></inertial>
    <collision><origin xyz="0 -0.08 0" rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="0.07" length="0.16"/></geometry></collision>
  </link>
  <link name="panda_link3">
    <inertial><origin xyz="0.027518 0.039252 -0.066502"/><mass value="3.228604"/><inertia ixx="0.037242" ixy="0" ixz="0" iyy="0.036155" iyz="0" izz="0.01083"/></inertial>
    <collision><origin xyz="0 0 -0.08"/><geometry><cylinder radius="0.07" length="0.16"/></geometry></collision>
  </link>
  <link name="panda_link4">
    <inertial><origin xyz="-0.05317 0.104419 0.027454"/><mass value="3.587895"/><inertia ixx="0.025853" ixy="0" ixz="0" iyy="0.019552" iyz="0" izz="0.028323"/></inertial>
    <collision><origin xyz="0 0.09 0" rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="0.07" length="0.18"/></geometry></collision>
  </link>
  <link name="panda_link5">
    <inertial><origin xyz="-0.011953 0.041065 -0.038437"/><mass value="1.225946"/><inertia ixx="0.035549" ixy="0" ixz="0" iyy="0.029474" iyz="0" izz="0.008627"/></inertial>
    <collision><origin xyz="0 0 -0.13"/><geometry><cylinder radius="0.06" length="0.26"/></geometry></collision>
  </link>
  <link name="panda_link6">
    <inertial><origin xyz="0.060149 -0.014117 -0.010517"/><mass value="1.666555"/><inertia ixx="0.001964" ixy="0" ixz="0" iyy="0.004354" iyz="0" izz="0.005433"/></inertial>
    <collision><origin xyz="0.04 0 0" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="0.06" length="0.08"/></geometry></collision>
  </link>
  <link name="panda_link7">
    <inertial><origin xyz="0.010517 -0.004252 0.061597"/><mass value="0.735522"/><inertia ixx="0.012516" ixy="0" ixz="0" iyy="0.010027" iyz="0" izz="0.004815"/></inertial>
    <collision><origin xyz="0 0 0.05"/><geometry><cylinder radius="0.05" length="0.1"/></geometry></collision>
  </link>
  <link name="panda_link8"/>
  <link name="panda_hand">
    <inertial><origin xyz="-0.01 0 0.03"/><mass value="0.73"/><inertia ixx="0.001" ixy="0" ixz="0" iyy="0.0025" iyz="0" izz="0.0017"/></inertial>
    <collision><origin xyz="0 0 0.04"/><geometry><box size="0.05 0.2 0.08"/></geometry></collision>
  </link>
  <link name="panda_hand_tcp"/>

  <joint name="panda_joint1" type="revolute">
    <parent link="panda_link0"/><child link="panda_link1"/>
    <origin xyz="0 0 0.333" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="87" velocity="2.175"/>
  </joint>
  <joint name="panda_joint2" type="revolute">
    <parent link="panda_link1"/><child link="panda_link2"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-1.7628" upper="1.7628" effort="87" velocity="2.175"/>
  </joint>
  <joint name="panda_joint3" type="revolute">
    <parent link="panda_link2"/><child link="panda_link3"/>
    <origin xyz="0 -0.316 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="87" velocity="2.175"/>
  </joint>
  <joint name="panda_joint4" type="revolute">
    <parent link="panda_link3"/><child link="panda_link4"/>
    <origin xyz="0.0825 0 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3.0718" upper="-0.0698" effort="87" velocity="2.175"/>
  </joint>
  <joint name="panda_joint5" type="revolute">
    <parent link="panda_link4"/><child link="panda_link5"/>
    <origin xyz="-0.0825 0.384 0" rpy="-1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="12" velocity="2.61"/>
  </joint>
  <joint name="panda_joint6" type="revolute">
    <parent link="panda_link5"/><child link="panda_link6"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-0.0175" upper="3.7525" effort="12" velocity="2.61"/>
  </joint>
  <joint name="panda_joint7" type="revolute">
    <parent link="panda_link6"/><child link="panda_link7"/>
    <origin xyz="0.088 0 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="12" velocity="2.61"/>
  </joint>
  <joint name="panda_joint8" type="fixed">
    <parent link="panda_link7"/><child link="panda_link8"/>
    <origin xyz="0 0 0.107" rpy="0 0 0"/>
  </joint>
  <joint name="panda_hand_joint" type="fixed">
    <parent link="panda_link8"/><child link="panda_hand"/>
    <origin xyz="0 0 0" rpy="0 0 -0.7853981633974483"/>
  </joint>
  <joint name="panda_hand_tcp_joint" type="fixed">
    <parent link="panda_hand"/><child link="panda_hand_tcp"/>
    <origin xyz="0 0 0.1034" rpy="0 0 0"/>
  </joint>
</robot>
