<!--
  greentwin's six-servo desk arm (paper section 3.2: base, shoulder, elbow, wrist pitch,
  wrist roll, gripper), the one description of it: the arm commander's joint limits, the
  twin's 3D page (GET /api/v1/arm/model), the collision guard and the Digital2Digital
  simulation all read this file. Metres, kilograms; joint ranges in degrees (qpos, ctrl and gains in radians).

  Frame: the origin is the centre of the mount's top face, z up; the scene places this frame
  (body "arm"). At zero angles the arm stands straight up; shoulder, elbow and wrist pitch
  turn about x (positive leans towards -y when the base is at 0), base and wrist roll about z.

  Servos: MG996R class, 11 kg·cm (1.08 N·m) stall torque and 0.14 s/60° (428 °/s) no-load
  speed at 6 V. A position actuator clamped at the stall torque, with joint damping of
  stall torque / no-load speed (0.144 N·m·s/rad), is the DC motor's straight torque–speed line:
  a joint pulling against nothing tops out at 428 °/s, one holding a load is slower.
  Armature: the rotor's inertia seen through the ~1:300 gear train (~1e-3 kg·m²).
  Collision: arm geoms are contype 1 / conaffinity 2, the scene's contype 2 / conaffinity 1,
  so the arm meets the scene and neither meets itself (self-collision is not checked).
-->
<mujoco model="greentwin_arm">
  <compiler angle="degree" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast"/>

  <default>
    <joint type="hinge" damping="0.144" armature="0.001" limited="true"/>
    <geom contype="1" conaffinity="2" rgba="0.69 0.72 0.75 1" friction="0.8 0.01 0.001"/>
    <position kp="20" kv="0.05" forcelimited="true" forcerange="-1.08 1.08"/>
    <default class="jaw">
      <joint type="slide" damping="110" armature="0.1" range="0.004 0.0195556"/>
      <geom type="box" size="0.004 0.01 0.025" pos="0 0 0.025" mass="0.01"/>
    </default>
  </default>

  <custom>
    <!-- gripper servo angle → jaw opening (each side), as the page always drew it:
         open_m = a + b · clip(deg, 0, c) / c with data = a b c -->
    <numeric name="gripper_open" data="0.004 0.02 90"/>
    <!-- so the jaws' range 0.004 … 0.0195556 m is the gripper servo's 0 … 70° -->
  </custom>

  <worldbody>
    <body name="arm">
      <!-- bolted to the mount: drawn, never a collision -->
      <geom name="plinth" type="cylinder" size="0.055 0.02" pos="0 0 0.02" mass="0.3"
            contype="0" conaffinity="0"/>
      <site name="mount" pos="0 0 0"/>
      <body name="base" pos="0 0 0.04">
        <joint name="base" axis="0 0 1" range="-90 90"/>
        <geom name="turntable" type="cylinder" size="0.035 0.012" pos="0 0 0.015" mass="0.075"/>
        <site name="base" pos="0 0 0"/>
        <body name="shoulder" pos="0 0 0.03">
          <joint name="shoulder" axis="1 0 0" range="-60 90"/>
          <geom name="upper_arm" type="capsule" fromto="0 0 0 0 0 0.105" size="0.015" mass="0.08"/>
          <site name="shoulder" pos="0 0 0"/>
          <body name="elbow" pos="0 0 0.105">
            <joint name="elbow" axis="1 0 0" range="-10 120"/>
            <geom name="forearm" type="capsule" fromto="0 0 0 0 0 0.098" size="0.015" mass="0.075"/>
            <site name="elbow" pos="0 0 0"/>
            <body name="wrist_pitch" pos="0 0 0.098">
              <joint name="wrist_pitch" axis="1 0 0" range="-90 90"/>
              <geom name="wrist" type="capsule" fromto="0 0 0 0 0 0.04" size="0.012" mass="0.06"/>
              <site name="wrist_pitch" pos="0 0 0"/>
              <body name="wrist_roll" pos="0 0 0.04">
                <joint name="wrist_roll" axis="0 0 1" range="-90 90"/>
                <geom name="gripper_servo" type="box" size="0.022 0.012 0.005" pos="0 0 0.005"
                      mass="0.055"/>
                <site name="wrist_roll" pos="0 0 0"/>
                <site name="grip" pos="0 0 0.05"/>
                <body name="jaw_left">
                  <joint name="jaw_left" class="jaw" axis="-1 0 0"/>
                  <geom name="jaw_left" class="jaw"/>
                </body>
                <body name="jaw_right">
                  <joint name="jaw_right" class="jaw" axis="1 0 0"/>
                  <geom name="jaw_right" class="jaw"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <equality>
    <!-- one servo opens both jaws symmetrically -->
    <joint joint1="jaw_right" joint2="jaw_left" polycoef="0 1 0 0 0"/>
  </equality>

  <actuator>
    <position name="base" joint="base" inheritrange="1"/>
    <position name="shoulder" joint="shoulder" inheritrange="1"/>
    <position name="elbow" joint="elbow" inheritrange="1"/>
    <position name="wrist_pitch" joint="wrist_pitch" inheritrange="1"/>
    <position name="wrist_roll" joint="wrist_roll" inheritrange="1"/>
    <!-- the gripper servo through its gears: 20 N at the jaws, full force 10 mm off -->
    <position name="gripper" joint="jaw_left" inheritrange="1" kp="2000" kv="0"
              forcerange="-20 20"/>
  </actuator>
</mujoco>
