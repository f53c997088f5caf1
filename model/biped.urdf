<?xml version="1.0"?>
<!-- NimbRo-OP-like kid-size biped; see README.md for the origin of every number. -->
<robot name="biped">
  <link name="trunk">
    <inertial>
      <origin xyz="0 0 0.160476" rpy="0 0 0"/>
      <mass value="4.2"/>
      <inertia ixx="0.055343" ixy="0" ixz="0" iyy="0.038183" iyz="0" izz="0.0248812"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.145" rpy="0 0 0"/>
      <geometry><box size="0.12 0.18 0.23"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0.145" rpy="0 0 0"/>
      <geometry><box size="0.12 0.18 0.23"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0.32" rpy="0 0 0"/>
      <geometry><box size="0.1 0.1 0.1"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0.32" rpy="0 0 0"/>
      <geometry><box size="0.1 0.1 0.1"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0.12 0.12" rpy="0 0 0"/>
      <geometry><box size="0.05 0.05 0.3"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0.12 0.12" rpy="0 0 0"/>
      <geometry><box size="0.05 0.05 0.3"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 -0.12 0.12" rpy="0 0 0"/>
      <geometry><box size="0.05 0.05 0.3"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 -0.12 0.12" rpy="0 0 0"/>
      <geometry><box size="0.05 0.05 0.3"/></geometry>
    </collision>
  </link>
  <link name="l_hip_yaw_link">
    <inertial>
      <origin xyz="0 0 0.015" rpy="0 0 0"/>
      <mass value="0.1"/>
      <inertia ixx="2.08333e-05" ixy="0" ixz="0" iyy="2.08333e-05" iyz="0" izz="2.66667e-05"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.015" rpy="0 0 0"/>
      <geometry><box size="0.04 0.04 0.03"/></geometry>
    </visual>
  </link>
  <joint name="l_hip_yaw" type="revolute">
    <parent link="trunk"/>
    <child link="l_hip_yaw_link"/>
    <origin xyz="0 0.055 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.8" upper="0.8" velocity="6.0" effort="8.4"/>
  </joint>
  <link name="l_hip_roll_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.2"/>
      <inertia ixx="6.83333e-05" ixy="0" ixz="0" iyy="0.000123333" iyz="0" izz="0.000108333"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.07 0.04 0.05"/></geometry>
    </visual>
  </link>
  <joint name="l_hip_roll" type="revolute">
    <parent link="l_hip_yaw_link"/>
    <child link="l_hip_roll_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.5" upper="0.5" velocity="6.0" effort="8.4"/>
  </joint>
  <link name="l_thigh">
    <inertial>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <mass value="0.3"/>
      <inertia ixx="0.00109" ixy="0" ixz="0" iyy="0.0010625" iyz="0" izz="0.0001525"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <geometry><box size="0.05 0.06 0.16"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <geometry><box size="0.05 0.06 0.16"/></geometry>
    </collision>
  </link>
  <joint name="l_hip_pitch" type="revolute">
    <parent link="l_hip_roll_link"/>
    <child link="l_thigh"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.9" upper="0.6" velocity="6.0" effort="8.4"/>
  </joint>
  <link name="l_shank">
    <inertial>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <mass value="0.25"/>
      <inertia ixx="0.000908333" ixy="0" ixz="0" iyy="0.000885417" iyz="0" izz="0.000127083"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <geometry><box size="0.05 0.06 0.16"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <geometry><box size="0.05 0.06 0.16"/></geometry>
    </collision>
  </link>
  <joint name="l_knee" type="revolute">
    <parent link="l_thigh"/>
    <child link="l_shank"/>
    <origin xyz="0 0 -0.2" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0" upper="2.6" velocity="6.0" effort="8.4"/>
  </joint>
  <link name="l_ankle_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.15"/>
      <inertia ixx="4e-05" ixy="0" ixz="0" iyy="5.125e-05" iyz="0" izz="5.125e-05"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.05 0.04 0.04"/></geometry>
    </visual>
  </link>
  <joint name="l_ankle_pitch" type="revolute">
    <parent link="l_shank"/>
    <child link="l_ankle_link"/>
    <origin xyz="0 0 -0.2" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.2" upper="1" velocity="6.0" effort="8.4"/>
  </joint>
  <link name="l_foot">
    <inertial>
      <origin xyz="0 0.02 -0.03" rpy="0 0 0"/>
      <mass value="0.15"/>
      <inertia ixx="0.00021625" ixy="0" ixz="0" iyy="0.00055625" iyz="0" izz="0.0007625"/>
    </inertial>
    <visual>
      <origin xyz="0 0.02 -0.03" rpy="0 0 0"/>
      <geometry><box size="0.21 0.13 0.02"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0.02 -0.03" rpy="0 0 0"/>
      <geometry><box size="0.21 0.13 0.02"/></geometry>
    </collision>
  </link>
  <joint name="l_ankle_roll" type="revolute">
    <parent link="l_ankle_link"/>
    <child link="l_foot"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.5" upper="0.5" velocity="6.0" effort="8.4"/>
  </joint>
  <link name="r_hip_yaw_link">
    <inertial>
      <origin xyz="0 0 0.015" rpy="0 0 0"/>
      <mass value="0.1"/>
      <inertia ixx="2.08333e-05" ixy="0" ixz="0" iyy="2.08333e-05" iyz="0" izz="2.66667e-05"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.015" rpy="0 0 0"/>
      <geometry><box size="0.04 0.04 0.03"/></geometry>
    </visual>
  </link>
  <joint name="r_hip_yaw" type="revolute">
    <parent link="trunk"/>
    <child link="r_hip_yaw_link"/>
    <origin xyz="0 -0.055 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.8" upper="0.8" velocity="6.0" effort="8.4"/>
  </joint>
  <link name="r_hip_roll_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.2"/>
      <inertia ixx="6.83333e-05" ixy="0" ixz="0" iyy="0.000123333" iyz="0" izz="0.000108333"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.07 0.04 0.05"/></geometry>
    </visual>
  </link>
  <joint name="r_hip_roll" type="revolute">
    <parent link="r_hip_yaw_link"/>
    <child link="r_hip_roll_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.5" upper="0.5" velocity="6.0" effort="8.4"/>
  </joint>
  <link name="r_thigh">
    <inertial>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <mass value="0.3"/>
      <inertia ixx="0.00109" ixy="0" ixz="0" iyy="0.0010625" iyz="0" izz="0.0001525"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <geometry><box size="0.05 0.06 0.16"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <geometry><box size="0.05 0.06 0.16"/></geometry>
    </collision>
  </link>
  <joint name="r_hip_pitch" type="revolute">
    <parent link="r_hip_roll_link"/>
    <child link="r_thigh"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.9" upper="0.6" velocity="6.0" effort="8.4"/>
  </joint>
  <link name="r_shank">
    <inertial>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <mass value="0.25"/>
      <inertia ixx="0.000908333" ixy="0" ixz="0" iyy="0.000885417" iyz="0" izz="0.000127083"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <geometry><box size="0.05 0.06 0.16"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <geometry><box size="0.05 0.06 0.16"/></geometry>
    </collision>
  </link>
  <joint name="r_knee" type="revolute">
    <parent link="r_thigh"/>
    <child link="r_shank"/>
    <origin xyz="0 0 -0.2" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0" upper="2.6" velocity="6.0" effort="8.4"/>
  </joint>
  <link name="r_ankle_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.15"/>
      <inertia ixx="4e-05" ixy="0" ixz="0" iyy="5.125e-05" iyz="0" izz="5.125e-05"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.05 0.04 0.04"/></geometry>
    </visual>
  </link>
  <joint name="r_ankle_pitch" type="revolute">
    <parent link="r_shank"/>
    <child link="r_ankle_link"/>
    <origin xyz="0 0 -0.2" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.2" upper="1" velocity="6.0" effort="8.4"/>
  </joint>
  <link name="r_foot">
    <inertial>
      <origin xyz="0 -0.02 -0.03" rpy="0 0 0"/>
      <mass value="0.15"/>
      <inertia ixx="0.00021625" ixy="0" ixz="0" iyy="0.00055625" iyz="0" izz="0.0007625"/>
    </inertial>
    <visual>
      <origin xyz="0 -0.02 -0.03" rpy="0 0 0"/>
      <geometry><box size="0.21 0.13 0.02"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 -0.02 -0.03" rpy="0 0 0"/>
      <geometry><box size="0.21 0.13 0.02"/></geometry>
    </collision>
  </link>
  <joint name="r_ankle_roll" type="revolute">
    <parent link="r_ankle_link"/>
    <child link="r_foot"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.5" upper="0.5" velocity="6.0" effort="8.4"/>
  </joint>
</robot>
