<?xml version="1.0" encoding="utf-8"?>
<!--
  Ghost Robotics Spirit 40, as used by Quad-SDK: mboreplay's own model.
  Written for mboreplay from the figures in DOMAIN.md section 1 (SI units).
  - Joint names are Quad-SDK's motor indices: per leg (abad, hip, knee)
    FL (8, 0, 1), BL (9, 2, 3), FR (10, 4, 5), BR (11, 6, 7).
    Links: body, hip<i>, upper<i>, lower<i>, toe<i>; i = 0 FL, 1 BL, 2 FR, 3 BR.
  - Every link frame is parallel to the body frame at q = 0. Right legs mirror y
    (origins and the upper-leg COM); the joint axes are not mirrored:
    abad +x, hip -y, knee +y on every leg.
  - At q = 0 the leg is folded: the upper leg points backwards (-x) from the hip
    and the lower leg forwards (+x) from the knee, so the toe sits at the hip joint.
  - Transmissions hold the gear ratio and the rotor inertia at the motor;
    mboreplay sets armature = reduction^2 * rotorInertia. No joint friction here:
    it is identified from logs.
  - Geometry is primitives only (no meshes). The <mujoco> element lets MuJoCo
    import the file directly.
-->
<robot name="spirit">
  <mujoco>
    <compiler discardvisual="true" fusestatic="false"/>
  </mujoco>

  <link name="body">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="7.388"/>
      <inertia ixx="0.0642" ixy="0" ixz="0" iyy="0.1285" iyz="0" izz="0.1285"/>
    </inertial>
    <visual>
      <geometry><box size="0.335 0.24 0.104"/></geometry>
    </visual>
    <collision>
      <geometry><box size="0.335 0.24 0.104"/></geometry>
    </collision>
  </link>

  <!-- ===== leg 0: front left ===== -->
  <link name="hip0">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.575"/>
      <inertia ixx="6.696e-4" ixy="0" ixz="0" iyy="6.696e-4" iyz="0" izz="8.697e-4"/>
    </inertial>
    <collision>
      <origin xyz="0 0.028 0" rpy="1.5707963268 0 0"/>
      <geometry><cylinder length="0.08" radius="0.055"/></geometry>
    </collision>
  </link>
  <joint name="8" type="revolute">
    <parent link="body"/>
    <child link="hip0"/>
    <origin xyz="0.2263 0.07 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit effort="21" velocity="37.7" lower="-0.707" upper="0.707"/>
  </joint>

  <link name="upper0">
    <inertial>
      <origin xyz="-0.04 -0.041 0" rpy="0 0 0"/>
      <mass value="0.792"/>
      <inertia ixx="5e-3" ixy="0" ixz="0" iyy="7e-3" iyz="0" izz="7e-3"/>
    </inertial>
    <collision>
      <origin xyz="-0.103 -0.022 0" rpy="0 0 0"/>
      <geometry><box size="0.206 0.022 0.055"/></geometry>
    </collision>
  </link>
  <joint name="0" type="revolute">
    <parent link="hip0"/>
    <child link="upper0"/>
    <origin xyz="0 0.10098 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit effort="21" velocity="37.7" lower="-1.57" upper="3.14"/>
  </joint>

  <link name="lower0">
    <inertial>
      <origin xyz="0.092 0 0" rpy="0 0 0"/>
      <mass value="0.096"/>
      <inertia ixx="1.3e-5" ixy="0" ixz="0" iyy="4.7e-4" iyz="0" izz="4.7e-4"/>
    </inertial>
    <collision>
      <origin xyz="0.103 0 0" rpy="0 1.5707963268 0"/>
      <geometry><cylinder length="0.206" radius="0.013"/></geometry>
    </collision>
  </link>
  <joint name="1" type="revolute">
    <parent link="upper0"/>
    <child link="lower0"/>
    <origin xyz="-0.206 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit effort="32" velocity="25.1" lower="-6.28" upper="6.28"/>
  </joint>

  <link name="toe0">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.015"/>
      <inertia ixx="2.5e-5" ixy="0" ixz="0" iyy="2.5e-5" iyz="0" izz="2.5e-5"/>
    </inertial>
    <collision>
      <geometry><sphere radius="0.02"/></geometry>
    </collision>
  </link>
  <joint name="jtoe0" type="fixed">
    <parent link="lower0"/>
    <child link="toe0"/>
    <origin xyz="0.206 0 0" rpy="0 0 0"/>
  </joint>

  <!-- ===== leg 1: back left ===== -->
  <link name="hip1">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.575"/>
      <inertia ixx="6.696e-4" ixy="0" ixz="0" iyy="6.696e-4" iyz="0" izz="8.697e-4"/>
    </inertial>
    <collision>
      <origin xyz="0 0.028 0" rpy="1.5707963268 0 0"/>
      <geometry><cylinder length="0.08" radius="0.055"/></geometry>
    </collision>
  </link>
  <joint name="9" type="revolute">
    <parent link="body"/>
    <child link="hip1"/>
    <origin xyz="-0.2263 0.07 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit effort="21" velocity="37.7" lower="-0.707" upper="0.707"/>
  </joint>

  <link name="upper1">
    <inertial>
      <origin xyz="-0.04 -0.041 0" rpy="0 0 0"/>
      <mass value="0.792"/>
      <inertia ixx="5e-3" ixy="0" ixz="0" iyy="7e-3" iyz="0" izz="7e-3"/>
    </inertial>
    <collision>
      <origin xyz="-0.103 -0.022 0" rpy="0 0 0"/>
      <geometry><box size="0.206 0.022 0.055"/></geometry>
    </collision>
  </link>
  <joint name="2" type="revolute">
    <parent link="hip1"/>
    <child link="upper1"/>
    <origin xyz="0 0.10098 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit effort="21" velocity="37.7" lower="-3.14" upper="1.57"/>
  </joint>

  <link name="lower1">
    <inertial>
      <origin xyz="0.092 0 0" rpy="0 0 0"/>
      <mass value="0.096"/>
      <inertia ixx="1.3e-5" ixy="0" ixz="0" iyy="4.7e-4" iyz="0" izz="4.7e-4"/>
    </inertial>
    <collision>
      <origin xyz="0.103 0 0" rpy="0 1.5707963268 0"/>
      <geometry><cylinder length="0.206" radius="0.013"/></geometry>
    </collision>
  </link>
  <joint name="3" type="revolute">
    <parent link="upper1"/>
    <child link="lower1"/>
    <origin xyz="-0.206 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit effort="32" velocity="25.1" lower="-6.28" upper="6.28"/>
  </joint>

  <link name="toe1">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.015"/>
      <inertia ixx="2.5e-5" ixy="0" ixz="0" iyy="2.5e-5" iyz="0" izz="2.5e-5"/>
    </inertial>
    <collision>
      <geometry><sphere radius="0.02"/></geometry>
    </collision>
  </link>
  <joint name="jtoe1" type="fixed">
    <parent link="lower1"/>
    <child link="toe1"/>
    <origin xyz="0.206 0 0" rpy="0 0 0"/>
  </joint>

  <!-- ===== leg 2: front right ===== -->
  <link name="hip2">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.575"/>
      <inertia ixx="6.696e-4" ixy="0" ixz="0" iyy="6.696e-4" iyz="0" izz="8.697e-4"/>
    </inertial>
    <collision>
      <origin xyz="0 -0.028 0" rpy="1.5707963268 0 0"/>
      <geometry><cylinder length="0.08" radius="0.055"/></geometry>
    </collision>
  </link>
  <joint name="10" type="revolute">
    <parent link="body"/>
    <child link="hip2"/>
    <origin xyz="0.2263 -0.07 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit effort="21" velocity="37.7" lower="-0.707" upper="0.707"/>
  </joint>

  <link name="upper2">
    <inertial>
      <origin xyz="-0.04 0.041 0" rpy="0 0 0"/>
      <mass value="0.792"/>
      <inertia ixx="5e-3" ixy="0" ixz="0" iyy="7e-3" iyz="0" izz="7e-3"/>
    </inertial>
    <collision>
      <origin xyz="-0.103 0.022 0" rpy="0 0 0"/>
      <geometry><box size="0.206 0.022 0.055"/></geometry>
    </collision>
  </link>
  <joint name="4" type="revolute">
    <parent link="hip2"/>
    <child link="upper2"/>
    <origin xyz="0 -0.10098 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit effort="21" velocity="37.7" lower="-1.57" upper="3.14"/>
  </joint>

  <link name="lower2">
    <inertial>
      <origin xyz="0.092 0 0" rpy="0 0 0"/>
      <mass value="0.096"/>
      <inertia ixx="1.3e-5" ixy="0" ixz="0" iyy="4.7e-4" iyz="0" izz="4.7e-4"/>
    </inertial>
    <collision>
      <origin xyz="0.103 0 0" rpy="0 1.5707963268 0"/>
      <geometry><cylinder length="0.206" radius="0.013"/></geometry>
    </collision>
  </link>
  <joint name="5" type="revolute">
    <parent link="upper2"/>
    <child link="lower2"/>
    <origin xyz="-0.206 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit effort="32" velocity="25.1" lower="-6.28" upper="6.28"/>
  </joint>

  <link name="toe2">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.015"/>
      <inertia ixx="2.5e-5" ixy="0" ixz="0" iyy="2.5e-5" iyz="0" izz="2.5e-5"/>
    </inertial>
    <collision>
      <geometry><sphere radius="0.02"/></geometry>
    </collision>
  </link>
  <joint name="jtoe2" type="fixed">
    <parent link="lower2"/>
    <child link="toe2"/>
    <origin xyz="0.206 0 0" rpy="0 0 0"/>
  </joint>

  <!-- ===== leg 3: back right ===== -->
  <link name="hip3">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.575"/>
      <inertia ixx="6.696e-4" ixy="0" ixz="0" iyy="6.696e-4" iyz="0" izz="8.697e-4"/>
    </inertial>
    <collision>
      <origin xyz="0 -0.028 0" rpy="1.5707963268 0 0"/>
      <geometry><cylinder length="0.08" radius="0.055"/></geometry>
    </collision>
  </link>
  <joint name="11" type="revolute">
    <parent link="body"/>
    <child link="hip3"/>
    <origin xyz="-0.2263 -0.07 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit effort="21" velocity="37.7" lower="-0.707" upper="0.707"/>
  </joint>

  <link name="upper3">
    <inertial>
      <origin xyz="-0.04 0.041 0" rpy="0 0 0"/>
      <mass value="0.792"/>
      <inertia ixx="5e-3" ixy="0" ixz="0" iyy="7e-3" iyz="0" izz="7e-3"/>
    </inertial>
    <collision>
      <origin xyz="-0.103 0.022 0" rpy="0 0 0"/>
      <geometry><box size="0.206 0.022 0.055"/></geometry>
    </collision>
  </link>
  <joint name="6" type="revolute">
    <parent link="hip3"/>
    <child link="upper3"/>
    <origin xyz="0 -0.10098 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit effort="21" velocity="37.7" lower="-3.14" upper="1.57"/>
  </joint>

  <link name="lower3">
    <inertial>
      <origin xyz="0.092 0 0" rpy="0 0 0"/>
      <mass value="0.096"/>
      <inertia ixx="1.3e-5" ixy="0" ixz="0" iyy="4.7e-4" iyz="0" izz="4.7e-4"/>
    </inertial>
    <collision>
      <origin xyz="0.103 0 0" rpy="0 1.5707963268 0"/>
      <geometry><cylinder length="0.206" radius="0.013"/></geometry>
    </collision>
  </link>
  <joint name="7" type="revolute">
    <parent link="upper3"/>
    <child link="lower3"/>
    <origin xyz="-0.206 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit effort="32" velocity="25.1" lower="-6.28" upper="6.28"/>
  </joint>

  <link name="toe3">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.015"/>
      <inertia ixx="2.5e-5" ixy="0" ixz="0" iyy="2.5e-5" iyz="0" izz="2.5e-5"/>
    </inertial>
    <collision>
      <geometry><sphere radius="0.02"/></geometry>
    </collision>
  </link>
  <joint name="jtoe3" type="fixed">
    <parent link="lower3"/>
    <child link="toe3"/>
    <origin xyz="0.206 0 0" rpy="0 0 0"/>
  </joint>

  <!-- ===== transmissions: gear ratio 6 (abad, hip), 12 (knee) ===== -->
  <transmission name="transmission_8">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="8">
      <hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface>
    </joint>
    <actuator name="motor_8">
      <hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface>
      <mechanicalReduction>6</mechanicalReduction>
      <rotorInertia>1e-4</rotorInertia>
    </actuator>
  </transmission>
  <transmission name="transmission_0">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="0">
      <hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface>
    </joint>
    <actuator name="motor_0">
      <hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface>
      <mechanicalReduction>6</mechanicalReduction>
      <rotorInertia>1e-4</rotorInertia>
    </actuator>
  </transmission>
  <transmission name="transmission_1">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="1">
      <hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface>
    </joint>
    <actuator name="motor_1">
      <hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface>
      <mechanicalReduction>12</mechanicalReduction>
      <rotorInertia>1e-4</rotorInertia>
    </actuator>
  </transmission>
  <transmission name="transmission_9">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="9">
      <hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface>
    </joint>
    <actuator name="motor_9">
      <hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface>
      <mechanicalReduction>6</mechanicalReduction>
      <rotorInertia>1e-4</rotorInertia>
    </actuator>
  </transmission>
  <transmission name="transmission_2">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="2">
      <hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface>
    </joint>
    <actuator name="motor_2">
      <hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface>
      <mechanicalReduction>6</mechanicalReduction>
      <rotorInertia>1e-4</rotorInertia>
    </actuator>
  </transmission>
  <transmission name="transmission_3">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="3">
      <hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface>
    </joint>
    <actuator name="motor_3">
      <hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface>
      <mechanicalReduction>12</mechanicalReduction>
      <rotorInertia>1e-4</rotorInertia>
    </actuator>
  </transmission>
  <transmission name="transmission_10">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="10">
      <hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface>
    </joint>
    <actuator name="motor_10">
      <hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface>
      <mechanicalReduction>6</mechanicalReduction>
      <rotorInertia>1e-4</rotorInertia>
    </actuator>
  </transmission>
  <transmission name="transmission_4">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="4">
      <hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface>
    </joint>
    <actuator name="motor_4">
      <hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface>
      <mechanicalReduction>6</mechanicalReduction>
      <rotorInertia>1e-4</rotorInertia>
    </actuator>
  </transmission>
  <transmission name="transmission_5">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="5">
      <hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface>
    </joint>
    <actuator name="motor_5">
      <hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface>
      <mechanicalReduction>12</mechanicalReduction>
      <rotorInertia>1e-4</rotorInertia>
    </actuator>
  </transmission>
  <transmission name="transmission_11">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="11">
      <hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface>
    </joint>
    <actuator name="motor_11">
      <hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface>
      <mechanicalReduction>6</mechanicalReduction>
      <rotorInertia>1e-4</rotorInertia>
    </actuator>
  </transmission>
  <transmission name="transmission_6">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="6">
      <hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface>
    </joint>
    <actuator name="motor_6">
      <hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface>
      <mechanicalReduction>6</mechanicalReduction>
      <rotorInertia>1e-4</rotorInertia>
    </actuator>
  </transmission>
  <transmission name="transmission_7">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="7">
      <hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface>
    </joint>
    <actuator name="motor_7">
      <hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface>
      <mechanicalReduction>12</mechanicalReduction>
      <rotorInertia>1e-4</rotorInertia>
    </actuator>
  </transmission>
</robot>
