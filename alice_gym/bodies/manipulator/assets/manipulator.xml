<!--
  alice-gym manipulator platform (report 9.4.2): a 0.5 m x 0.5 m table and a
  SCARA-style arm mounted beside it, ending in a vertical yellow cylinder with a
  suction cup.  World x, y equal the workspace x, y; the table top is at z = 0.

  Blocks and their suction welds are added programmatically by
  alice_gym.bodies.manipulator.embodiment (one free body and one inactive weld per object).

  Kinematics (all hinge axes vertical):
    shoulder at (0.25, -0.12, 0.30), link 1 = 0.40 m, link 2 = 0.35 m,
    lift (prismatic, tool tip height above the table top = q_lift),
    wrist yaw; tool yaw in the world = q_shoulder + q_elbow + q_wrist.
-->
<mujoco model="alice_gym_manipulator">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" gravity="0 0 -9.81" integrator="implicitfast" cone="elliptic"
          impratio="10"/>
  <size memory="8M"/>

  <visual>
    <global offwidth="1280" offheight="1280"/>
    <quality shadowsize="2048"/>
    <headlight ambient="0.3 0.3 0.3" diffuse="0.35 0.35 0.35" specular="0.1 0.1 0.1"/>
  </visual>

  <asset>
    <texture name="grid" type="2d" builtin="checker" width="500" height="500"
             rgb1="0.82 0.8 0.74" rgb2="0.7 0.68 0.62" mark="edge" markrgb="0.6 0.6 0.6"/>
    <material name="table_top" texture="grid" texrepeat="5 5" texuniform="false"/>
    <texture name="floor_tex" type="2d" builtin="flat" width="64" height="64" rgb1="0.45 0.47 0.5"/>
    <material name="floor" texture="floor_tex"/>
    <material name="metal" rgba="0.55 0.57 0.6 1" specular="0.4"/>
    <material name="link" rgba="0.25 0.3 0.38 1" specular="0.3"/>
    <material name="tool" rgba="0.95 0.85 0.1 1" specular="0.3"/>
    <material name="cup" rgba="0.15 0.15 0.15 1"/>
  </asset>

  <default>
    <geom friction="0.5 0.005 0.0001" solref="0.004 1" solimp="0.95 0.99 0.001"/>
    <default class="visual">
      <geom contype="0" conaffinity="0" group="1" density="0"/>
    </default>
    <default class="arm_link">
      <geom contype="0" conaffinity="0" group="1" material="link"/>
    </default>
    <default class="arm_joint">
      <joint damping="0" armature="0.05" frictionloss="0"/>
    </default>
  </default>

  <worldbody>
    <light name="key" pos="0.25 0.25 1.5" dir="0 0 -1" diffuse="0.6 0.6 0.6" castshadow="true"/>
    <light name="fill" pos="0.9 -0.6 1.0" dir="-0.6 0.6 -0.6" diffuse="0.25 0.25 0.25"
           castshadow="false"/>
    <camera name="overview" pos="0.25 -0.22 1.25" xyaxes="1 0 0 0 0.934 0.358" fovy="38"/>
    <camera name="top" pos="0.25 0.25 1.2" xyaxes="1 0 0 0 1 0" fovy="28"/>

    <geom name="floor" type="plane" pos="0.25 0.25 -0.75" size="2 2 0.1" material="floor"/>
    <!-- table: top surface at z = 0, covering the workspace [0, 0.5] x [0, 0.5] -->
    <geom name="table" type="box" pos="0.25 0.25 -0.02" size="0.25 0.25 0.02"
          material="table_top"/>
    <geom name="leg1" class="visual" type="box" pos="0.02 0.02 -0.39" size="0.02 0.02 0.35"
          material="metal"/>
    <geom name="leg2" class="visual" type="box" pos="0.48 0.02 -0.39" size="0.02 0.02 0.35"
          material="metal"/>
    <geom name="leg3" class="visual" type="box" pos="0.02 0.48 -0.39" size="0.02 0.02 0.35"
          material="metal"/>
    <geom name="leg4" class="visual" type="box" pos="0.48 0.48 -0.39" size="0.02 0.02 0.35"
          material="metal"/>

    <!-- arm pedestal beside the table's lower edge -->
    <geom name="pedestal" class="visual" type="cylinder" fromto="0.25 -0.12 -0.75 0.25 -0.12 0.27"
          size="0.05" material="metal"/>

    <body name="link1" pos="0.25 -0.12 0.30">
      <joint name="shoulder" class="arm_joint" type="hinge" axis="0 0 1" range="-1.75 3.3"
             damping="60" armature="0.2"/>
      <geom class="arm_link" type="cylinder" fromto="0 0 -0.03 0 0 0.03" size="0.055"/>
      <geom class="arm_link" type="box" pos="0.2 0 0" size="0.2 0.035 0.025" mass="3.0"/>
      <geom class="arm_link" type="cylinder" fromto="0.4 0 -0.03 0.4 0 0.03" size="0.045"
            mass="0.6"/>
      <body name="link2" pos="0.40 0 -0.055">
        <joint name="elbow" class="arm_joint" type="hinge" axis="0 0 1" range="0.05 2.9"
               damping="20" armature="0.1"/>
        <geom class="arm_link" type="box" pos="0.175 0 0" size="0.175 0.03 0.022" mass="1.8"/>
        <geom class="arm_link" type="cylinder" fromto="0.35 0 -0.03 0.35 0 0.03" size="0.035"
              mass="0.5"/>
        <!-- quill: vertical prismatic joint; the tool tip is at world z = q_lift -->
        <body name="quill" pos="0.35 0 -0.245">
          <joint name="lift" class="arm_joint" type="slide" axis="0 0 1" range="0.0 0.20"
                 damping="120" armature="0.5"/>
          <inertial pos="0 0 0.25" mass="0.2" diaginertia="0.0005 0.0005 0.0002"/>
          <body name="tool">
            <joint name="wrist" class="arm_joint" type="hinge" axis="0 0 1" range="-6.2832 6.2832"
                   damping="0.6" armature="0.005"/>
            <geom name="tool_cylinder" type="cylinder" fromto="0 0 0.012 0 0 0.27" size="0.012"
                  material="tool" mass="0.35"/>
            <geom name="tool_mark" class="visual" type="box" pos="0.013 0 0.06"
                  size="0.006 0.003 0.02" rgba="0.8 0.2 0.1 1"/>
            <geom name="cup" type="cylinder" fromto="0 0 0.0 0 0 0.012" size="0.016"
                  material="cup" mass="0.03"/>
            <site name="tip" pos="0 0 0" size="0.004" rgba="1 0 1 1"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="shoulder" joint="shoulder" kp="900" ctrlrange="-1.75 3.3" forcerange="-150 150"/>
    <position name="elbow" joint="elbow" kp="400" ctrlrange="0.05 2.9" forcerange="-80 80"/>
    <position name="lift" joint="lift" kp="6000" ctrlrange="0.0 0.20" forcerange="-200 200"/>
    <position name="wrist" joint="wrist" kp="8" ctrlrange="-6.2832 6.2832" forcerange="-4 4"/>
  </actuator>
</mujoco>
