<?xml version="1.0"?>
<!-- FANUC CRX-10iA/L, kinematics only (no geometry; placeholder inertias), for the tests of the
     pose a FANUC controller reports (tests/hardware/test_fanuc_pose.py). Lengths are the
     CRX-10iA/L's (the same as the CRX-20iA/L's, REFERENCE.md section 3): J2 axis 0.245 m above
     the base, J2->J3 0.710 m along z, J3->J5 0.540 m along x, wrist offset 0.150 m along -y,
     J5->flange 0.160 m along x. Joint axes z, y, -y, -x, -y, -x; every frame parallel to
     base_link at q = 0; q3 is the URDF-style (independent) elbow angle. Frames and names as in
     models/crx25ia (flange +x out of the face; fanuc_world, faceplate). -->
<robot name="crx10ia_l">
  <link name="base_link">
    <inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="link_1">
    <inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="link_2">
    <inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="link_3">
    <inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="link_4">
    <inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="link_5">
    <inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="link_6">
    <inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="joint_1" type="revolute">
    <parent link="base_link"/><child link="link_1"/>
    <origin xyz="0 0 0.245" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3.14159" upper="3.14159" effort="500" velocity="2.0944"/>
  </joint>
  <joint name="joint_2" type="revolute">
    <parent link="link_1"/><child link="link_2"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-3.14159" upper="3.14159" effort="500" velocity="2.0944"/>
  </joint>
  <joint name="joint_3" type="revolute">
    <parent link="link_2"/><child link="link_3"/>
    <origin xyz="0 0 0.710" rpy="0 0 0"/><axis xyz="0 -1 0"/>
    <limit lower="-4.71239" upper="4.71239" effort="300" velocity="3.1416"/>
  </joint>
  <joint name="joint_4" type="revolute">
    <parent link="link_3"/><child link="link_4"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="-1 0 0"/>
    <limit lower="-3.31613" upper="3.31613" effort="100" velocity="3.1416"/>
  </joint>
  <joint name="joint_5" type="revolute">
    <parent link="link_4"/><child link="link_5"/>
    <origin xyz="0.540 0 0" rpy="0 0 0"/><axis xyz="0 -1 0"/>
    <limit lower="-3.14159" upper="3.14159" effort="100" velocity="3.1416"/>
  </joint>
  <joint name="joint_6" type="revolute">
    <parent link="link_5"/><child link="link_6"/>
    <origin xyz="0 -0.150 0" rpy="0 0 0"/><axis xyz="-1 0 0"/>
    <limit lower="-3.92699" upper="3.92699" effort="100" velocity="3.1416"/>
  </joint>
  <frame name="flange" link="link_6" xyz="0.160 0 0" rpy="0 0 0"/>
  <frame name="tool0" link="link_6" xyz="0.160 0 0" rpy="3.141592654 -1.570796327 0"/>
  <frame name="fanuc_world" link="base_link" xyz="0 0 0.245" rpy="0 0 0"/>
  <frame name="faceplate" link="link_6" xyz="0.160 0 0" rpy="3.141592654 -1.570796327 0"/>
</robot>
