<!--
  arm9: a social robot's right arm built from Dynamixel X-series servos, about 70 % of human size.
  The only place joint ranges and kinematics live. The servo numbers in the default classes are
  copied from styler/servos.py (the registry); tests/test_models.py fails if they disagree.

  Frame: x forward, y to the robot's left, z up; the origin is the top of the fixed pelvis block.
  The table top is 0.18 m lower, from 0.17 m in front of the robot: the hanging hand clears it.
  Lengths in metres, angles in radians.

  Joints, in order, and their sign conventions (all zero = standing upright, arm hanging straight
  down, palm facing the thigh, thumb forward):
    sternum_flex   + leans the chest forward              (XM540-W270)
    sternum_twist  + turns the chest to its left          (XM540-W270)
    shoulder_flex  + raises the arm forward               (XM540-W270)
    shoulder_abd   + raises the arm out to the side       (XM540-W270)
    shoulder_rot   + rotates the upper arm inward         (XM430-W350)
    elbow_flex     + bends the elbow                      (XM540-W150)
    wrist_pron     + pronates (palm turns backward/down)  (XL430-W250)
    wrist_flex     + flexes the wrist toward the palm     (XL430-W250)
    wrist_dev      + radial deviation (toward the thumb)  (XC330-T288)
  The three shoulder axes meet at the shoulder centre; the two wrist axes at the wrist centre.

  Joint damping is the servo's back-EMF slope (stall torque / no-load speed): with the actuator
  clamped at ±stall torque this reproduces the voltage-limited torque-speed line exactly.

  sternum_flex carries the whole arm: a counterbalance spring (torsion or gas spring, 1.0 N·m/rad,
  neutral at -1.0 rad, so it pulls the chest back with 1.0 N·m when upright and 1.7 N·m at full
  lean) takes the arm's forward gravity load off its servo. Without it the neutral gestures use up
  to 81 % of the XM540-W270's continuous torque and most emotional leans exceed it; with it, at most
  48 %. Unpowered, the spring rests the chest against its back limit.
-->
<mujoco model="arm9">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast"/>

  <visual>
    <global offwidth="1280" offheight="960"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5"/>
  </visual>

  <default>
    <geom contype="1" conaffinity="1" rgba="0.82 0.82 0.86 1" density="0"/>
    <site size="0.012" rgba="1 0.4 0.1 1" group="3"/>
    <joint type="hinge" limited="true"/>
    <default class="XM540-W270">
      <joint armature="0.09" damping="3.374" frictionloss="0.03"/>
      <position kp="48.82" forcerange="-10.6 10.6" inheritrange="1"/>
    </default>
    <default class="XM540-W150">
      <joint armature="0.028" damping="1.3153" frictionloss="0.03"/>
      <position kp="33.61" forcerange="-7.3 7.3" inheritrange="1"/>
    </default>
    <default class="XM430-W350">
      <joint armature="0.045" damping="0.8512" frictionloss="0.03"/>
      <position kp="18.88" forcerange="-4.1 4.1" inheritrange="1"/>
    </default>
    <default class="XL430-W250">
      <joint armature="0.012" damping="0.2348" frictionloss="0.02"/>
      <position kp="5.525" forcerange="-1.5 1.5" inheritrange="1"/>
    </default>
    <default class="XC330-T288">
      <joint armature="0.0025" damping="0.1345" frictionloss="0.01"/>
      <position kp="2.302" forcerange="-1.0 1.0" inheritrange="1"/>
    </default>
    <default class="scene">
      <geom rgba="0.55 0.42 0.3 1"/>
    </default>
    <default class="servo">
      <geom contype="0" conaffinity="0" group="1" rgba="0.12 0.12 0.14 1"/>
    </default>
  </default>

  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.92 0.94 0.97" rgb2="0.55 0.6 0.68"
             width="512" height="3072"/>
    <texture name="grid" type="2d" builtin="checker" width="512" height="512"
             rgb1="0.78 0.8 0.82" rgb2="0.7 0.72 0.75"/>
    <material name="grid" texture="grid" texrepeat="6 6"/>
  </asset>

  <worldbody>
    <light pos="0.6 -0.8 1.6" dir="-0.4 0.5 -1" diffuse="0.7 0.7 0.7"/>
    <geom name="floor" type="plane" pos="0 0 -0.75" size="2 2 0.05" material="grid"
          contype="0" conaffinity="0"/>
    <geom name="table" class="scene" type="box" pos="0.43 0 -0.2" size="0.26 0.5 0.02"/>
    <geom name="pelvis" type="box" pos="0 0 -0.05" size="0.08 0.12 0.05"/>
    <geom name="stand" type="cylinder" pos="0 0 -0.425" size="0.03 0.325" contype="0"
          conaffinity="0" rgba="0.3 0.3 0.33 1"/>
    <geom name="table_leg_l" class="scene" type="box" pos="0.43 0.45 -0.485" size="0.02 0.02 0.265"
          contype="0" conaffinity="0"/>
    <geom name="table_leg_r" class="scene" type="box" pos="0.43 -0.45 -0.485" size="0.02 0.02 0.265"
          contype="0" conaffinity="0"/>

    <body name="sternum" pos="0 0 0.04">
      <joint name="sternum_flex" class="XM540-W270" axis="0 1 0" range="-0.3 0.7"
             stiffness="1.0" springref="-1.0"/>
      <inertial pos="0 0 0.02" mass="0.25" diaginertia="3e-4 3e-4 3e-4"/>
      <geom class="servo" type="box" pos="0 0 0.02" size="0.017 0.025 0.034"/>
      <body name="chest" pos="0 0 0.04">
        <joint name="sternum_twist" class="XM540-W270" axis="0 0 1" range="-0.7 0.7"/>
        <inertial pos="0 0 0.15" mass="0.9" diaginertia="0.008 0.006 0.006"/>
        <geom name="chest" type="box" pos="0 0 0.15" size="0.07 0.11 0.13"/>
        <geom name="head" type="sphere" pos="0.01 0 0.36" size="0.075"/>
        <site name="chest" pos="0.07 0 0.2"/>
        <body name="shoulder" pos="0 -0.16 0.27">
          <joint name="shoulder_flex" class="XM540-W270" axis="0 -1 0" range="-0.9 2.8"/>
          <inertial pos="0 0 0" mass="0.22" diaginertia="2e-4 2e-4 2e-4"/>
          <geom class="servo" type="box" size="0.025 0.017 0.034"/>
          <body name="shoulder_yoke">
            <joint name="shoulder_abd" class="XM540-W270" axis="-1 0 0" range="-0.35 2.8"/>
            <inertial pos="0 0 -0.02" mass="0.05" diaginertia="2e-5 2e-5 2e-5"/>
            <body name="upper_arm">
              <joint name="shoulder_rot" class="XM430-W350" axis="0 0 1" range="-1.75 1.5"/>
              <inertial pos="0 0 -0.128" mass="0.423" diaginertia="0.0024 0.0024 0.0003"/>
              <geom name="upper_arm" type="capsule" fromto="0 0 -0.04 0 0 -0.19" size="0.032"/>
              <geom class="servo" type="box" pos="0 0 -0.2" size="0.024 0.03 0.034"/>
              <body name="forearm" pos="0 0 -0.22">
                <joint name="elbow_flex" class="XM540-W150" axis="0 -1 0" range="0 2.6"/>
                <inertial pos="0 0 -0.03" mass="0.12" diaginertia="1.2e-4 1.2e-4 4e-5"/>
                <body name="forearm_distal">
                  <joint name="wrist_pron" class="XL430-W250" axis="0 0 1" range="-1.3 1.3"/>
                  <inertial pos="0 0 -0.12" mass="0.15" diaginertia="5e-4 5e-4 6e-5"/>
                  <geom name="forearm" type="capsule" fromto="0 0 -0.04 0 0 -0.15" size="0.028"/>
                  <site name="wrist" pos="0 0 -0.175"/>
                  <body name="wrist" pos="0 0 -0.175">
                    <joint name="wrist_flex" class="XL430-W250" axis="1 0 0" range="-1.3 1.2"/>
                    <inertial pos="0 0 0" mass="0.04" diaginertia="1e-5 1e-5 1e-5"/>
                    <body name="hand">
                      <joint name="wrist_dev" class="XC330-T288" axis="0 -1 0" range="-0.5 0.35"/>
                      <inertial pos="0 0 -0.05" mass="0.12" diaginertia="1.3e-4 1.6e-4 5e-5"/>
                      <geom name="hand" type="box" pos="0 0 -0.06" size="0.04 0.015 0.05"
                            rgba="0.95 0.75 0.6 1"/>
                      <site name="hand" pos="0 0 -0.09"/>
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

  <contact>
    <exclude body1="chest" body2="upper_arm"/>
    <exclude body1="upper_arm" body2="forearm_distal"/>
    <exclude body1="forearm_distal" body2="hand"/>
    <exclude body1="world" body2="sternum"/>
  </contact>

  <actuator>
    <position name="sternum_flex" joint="sternum_flex" class="XM540-W270"/>
    <position name="sternum_twist" joint="sternum_twist" class="XM540-W270"/>
    <position name="shoulder_flex" joint="shoulder_flex" class="XM540-W270"/>
    <position name="shoulder_abd" joint="shoulder_abd" class="XM540-W270"/>
    <position name="shoulder_rot" joint="shoulder_rot" class="XM430-W350"/>
    <position name="elbow_flex" joint="elbow_flex" class="XM540-W150"/>
    <position name="wrist_pron" joint="wrist_pron" class="XL430-W250"/>
    <position name="wrist_flex" joint="wrist_flex" class="XL430-W250"/>
    <position name="wrist_dev" joint="wrist_dev" class="XC330-T288"/>
  </actuator>

  <keyframe>
    <key name="rest" qpos="0 0 0.1 0.12 0 0.35 0 0 0" ctrl="0 0 0.1 0.12 0 0.35 0 0 0"/>
  </keyframe>
</mujoco>
