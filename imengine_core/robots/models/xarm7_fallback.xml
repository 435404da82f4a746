<!--
  UFactory xArm7 with a parallel-jaw gripper, written from the manufacturer's published
  kinematics (xArm7 modified-DH offsets d1 = 267, d3 = 293, a3 = 52.5, a4 = 77.5,
  d5 = 342.5, a6 = 76, d7 = 97 [mm]; joint ranges from the xArm user manual) with simple
  capsule geometry instead of the CAD meshes. Body frames follow MuJoCo Menagerie's
  ufactory_xarm7 so either model drives the same joint names. The gripper is a
  two-finger slide stand-in for the xArm gripper: 0-85 mm stroke, TCP 172 mm past the
  flange (the xArm gripper's published TCP offset). Finger pads 22 x 10 x 50 mm: Menagerie's
  xArm gripper has 4 mm collision pads on fingertips about 10 mm thick.
-->
<mujoco model="xarm7_fallback">
  <compiler angle="radian" autolimits="true"/>
  <default>
    <default class="arm">
      <joint axis="0 0 1" damping="2" armature="0.1" frictionloss="0.1"/>
      <geom type="capsule" contype="2" conaffinity="1" rgba="0.92 0.92 0.94 1" group="1" density="0"/>
      <position kp="2000" kv="80" forcerange="-60 60" ctrlrange="-6.2832 6.2832"/>
    </default>
    <default class="finger">
      <joint type="slide" damping="10" armature="0.01" range="0 0.0425"/>
      <geom type="box" contype="2" conaffinity="1" friction="1.5 0.02 0.002" rgba="0.25 0.25 0.27 1"
            group="1" density="0" condim="4" solref="0.004 1"/>
    </default>
  </default>
  <worldbody>
    <body name="link_base" childclass="arm" gravcomp="1">
      <inertial pos="0 0 0.09" mass="2.7" diaginertia="0.01 0.01 0.01"/>
      <geom name="base_col" fromto="0 0 0.02 0 0 0.2" size="0.065"/>
      <body name="link1" pos="0 0 0.267" gravcomp="1">
        <inertial pos="0 0 -0.03" mass="2.4" diaginertia="0.01 0.01 0.008"/>
        <joint name="joint1" range="-6.2832 6.2832"/>
        <geom name="link1_col" fromto="0 0 -0.07 0 0 0.02" size="0.055"/>
        <body name="link2" quat="1 -1 0 0" gravcomp="1">
          <inertial pos="0 -0.12 0" mass="2.1" diaginertia="0.015 0.004 0.015"/>
          <joint name="joint2" range="-2.059 2.0944"/>
          <geom name="link2_col" fromto="0 0 0 0 -0.25 0" size="0.05"/>
          <body name="link3" pos="0 -0.293 0" quat="1 1 0 0" gravcomp="1">
            <inertial pos="0.03 0 -0.03" mass="1.6" diaginertia="0.005 0.005 0.004"/>
            <joint name="joint3" range="-6.2832 6.2832"/>
            <geom name="link3_col" fromto="0 0 -0.06 0.0525 0 0" size="0.045"/>
            <body name="link4" pos="0.0525 0 0" quat="1 1 0 0" gravcomp="1">
              <inertial pos="0.04 -0.15 0" mass="1.6" diaginertia="0.012 0.003 0.012"/>
              <joint name="joint4" range="-0.19198 3.927"/>
              <geom name="link4_col" fromto="0 0 0 0.0775 -0.09 0" size="0.045"/>
              <geom name="link4b_col" fromto="0.0775 -0.09 0 0.0775 -0.30 0" size="0.042"/>
              <body name="link5" pos="0.0775 -0.3425 0" quat="1 1 0 0" gravcomp="1">
                <inertial pos="0 0 -0.02" mass="1.1" diaginertia="0.003 0.003 0.002"/>
                <joint name="joint5" range="-6.2832 6.2832"/>
                <geom name="link5_col" fromto="0 0 -0.05 0 0 0.0" size="0.04"/>
                <body name="link6" quat="1 1 0 0" gravcomp="1">
                  <inertial pos="0.04 0.04 0" mass="1.0" diaginertia="0.002 0.002 0.002"/>
                  <joint name="joint6" range="-1.69297 3.14159"/>
                  <geom name="link6_col" fromto="0 0 0 0.076 0.06 0" size="0.04"/>
                  <body name="link7" pos="0.076 0.097 0" quat="1 -1 0 0" gravcomp="1">
                    <inertial pos="0 0 0.06" mass="0.9" diaginertia="0.002 0.002 0.001"/>
                    <joint name="joint7" range="-6.2832 6.2832"/>
                    <geom name="link7_col" fromto="0 0 -0.03 0 0 0.04" size="0.038"/>
                    <geom name="palm_col" type="box" pos="0 0 0.075" size="0.025 0.06 0.03"/>
                    <site name="link_tcp" pos="0 0 0.172" size="0.005" group="4"/>
                    <camera name="wrist" pos="0.07 0 0.06" xyaxes="0 -1 0 0.64 0 0.77" fovy="75"/>
                    <body name="left_finger" pos="0 0 0.105" gravcomp="1">
                      <inertial pos="0 0.01 0.04" mass="0.05" diaginertia="1e-5 1e-5 1e-5"/>
                      <joint name="left_finger_joint" class="finger" axis="0 1 0"/>
                      <geom name="left_pad" class="finger" pos="0 0.005 0.062" size="0.011 0.005 0.025"/>
                      <geom name="left_link" class="finger" pos="0 0.006 0.02" size="0.011 0.004 0.02"/>
                    </body>
                    <body name="right_finger" pos="0 0 0.105" gravcomp="1">
                      <inertial pos="0 -0.01 0.04" mass="0.05" diaginertia="1e-5 1e-5 1e-5"/>
                      <joint name="right_finger_joint" class="finger" axis="0 -1 0"/>
                      <geom name="right_pad" class="finger" pos="0 -0.005 0.062" size="0.011 0.005 0.025"/>
                      <geom name="right_link" class="finger" pos="0 -0.006 0.02" size="0.011 0.004 0.02"/>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <equality>
    <joint joint1="right_finger_joint" joint2="left_finger_joint" polycoef="0 1 0 0 0"/>
  </equality>
  <actuator>
    <position name="act1" joint="joint1" class="arm"/>
    <position name="act2" joint="joint2" class="arm"/>
    <position name="act3" joint="joint3" class="arm"/>
    <position name="act4" joint="joint4" class="arm" kp="1500"/>
    <position name="act5" joint="joint5" class="arm" kp="800" kv="30" forcerange="-30 30"/>
    <position name="act6" joint="joint6" class="arm" kp="800" kv="30" forcerange="-30 30"/>
    <position name="act7" joint="joint7" class="arm" kp="500" kv="20" forcerange="-20 20"/>
    <position name="gripper" joint="left_finger_joint" kp="400" kv="10" forcerange="-30 30" ctrlrange="0 0.0425"/>
  </actuator>
</mujoco>
