<?xml version="1.0"?>
<!-- The paper's two-link arm (section VI) in a rigid-body realisation (../shared/paper/NOTES.md):
     link 1 of length 1 with its centre of mass on joint 1 and inertia 7/12 about it; link 2 of
     mass 2.75 with its centre of mass 12/11 from joint 2 and inertia 3.4 - 2.75 (12/11)^2 about it.
     Planar in x-y, joints about z, angles from the horizontal x axis; load with gravity along -y.
     It reproduces D, C and G of TwoLinkArm.paper() exactly (alpha 6.7333, beta 3.4, eps 3, eta 0,
     e1 = -7/12, e2 = 9.81). -->
<robot name="paper_two_link">
  <link name="base"/>
  <link name="link1">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.5833333333333334" iyz="0" izz="0.5833333333333334"/>
    </inertial>
  </link>
  <link name="link2">
    <inertial>
      <origin xyz="1.0909090909090908 0 0" rpy="0 0 0"/>
      <mass value="2.75"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.1272727272727272" iyz="0" izz="0.1272727272727272"/>
    </inertial>
  </link>
  <joint name="joint1" type="revolute">
    <parent link="base"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-12.566370614359172" upper="12.566370614359172" effort="1000" velocity="100"/>
  </joint>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="1 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-12.566370614359172" upper="12.566370614359172" effort="1000" velocity="100"/>
  </joint>
</robot>
