<?xml version="1.0"?>
<robot name="testbot">
  <link name="base"/>
  <link name="pan_link"/>
  <link name="tilt_link"/>
  <link name="camera_optical"/>
  <link name="link1"/>
  <link name="link2"/>
  <link name="link3"/>
  <link name="link4"/>
  <link name="finger_link"/>
  <joint name="head_pan" type="revolute">
    <parent link="base"/><child link="pan_link"/>
    <origin xyz="0 0 1.2" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-1.5" upper="1.5" effort="1" velocity="1"/>
  </joint>
  <joint name="head_tilt" type="revolute">
    <parent link="pan_link"/><child link="tilt_link"/>
    <origin xyz="0.05 0 0.1" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-0.3" upper="1.2" effort="1" velocity="1"/>
  </joint>
  <joint name="camera_joint" type="fixed">
    <parent link="tilt_link"/><child link="camera_optical"/>
    <origin xyz="0.05 0 0.05" rpy="-1.5707963267948966 0 -1.5707963267948966"/>
  </joint>
  <joint name="j1" type="continuous">
    <parent link="base"/><child link="link1"/>
    <origin xyz="0.5 0 0.5" rpy="0 0 0"/><axis xyz="0 0 1"/>
  </joint>
  <joint name="j2" type="revolute">
    <parent link="link1"/><child link="link2"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2.0" upper="2.0" effort="1" velocity="1"/>
  </joint>
  <joint name="j3" type="revolute">
    <parent link="link2"/><child link="link3"/>
    <origin xyz="0 0 0.4" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2.5" upper="1.0" effort="1" velocity="1"/>
  </joint>
  <joint name="j4" type="revolute">
    <parent link="link3"/><child link="link4"/>
    <origin xyz="0 0 0.35" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3.0" upper="3.0" effort="1" velocity="1"/>
  </joint>
  <joint name="finger" type="revolute">
    <parent link="link4"/><child link="finger_link"/>
    <origin xyz="0.03 0 0.1" rpy="0 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-0.5" upper="0.5" effort="1" velocity="1"/>
  </joint>
</robot>
