<!--
  jaxdmp five-link planar biped (torso, two thighs, two shanks; hips and knees).

  Masses, lengths, centres of mass and inertias after the RABBIT biped
  (Chevallereau et al., IEEE Control Systems Magazine 23(5), 2003):
    torso 0.625 m, 12 kg, CoM 0.24 m above the hip, I = 1.33 kg m^2
    thigh 0.400 m, 6.8 kg, CoM 0.11 m below the hip, I = 0.47 kg m^2
    shank 0.400 m, 3.2 kg, CoM 0.24 m below the knee, I = 0.20 kg m^2
  (the published inertias include the reflected inertia of the gear motors).
  Feet: the shank ends in an arc foot, a sphere of radius 0.2 m whose lowest point is the
  shank tip (leg length 0.8 m), so that the contact point rolls forward as the shank
  turns, as in McGeer's passive walkers and like the human foot's roll-over shape
  (radius about 0.3 of leg length). In our first search (CMA-ES, 1,200 rollouts per
  setting) no point-foot gait walked forward for 10 s; arc feet of 0.2 m did, and 0.1 m
  and 0.3 m did worse.
  Planar: the root has x, z slides and a pitch hinge; all hinges turn about -y, so a
  positive angle swings a limb forward (hip flexion), and a knee bends at negative
  angles. Only the two point feet (spheres at the shank tips) touch the floor, through
  explicit contact pairs. Joint actuators are PD position servos with the report's
  Table II gains (k_pos, k_vel); targets are clipped to the joint range.
-->
<mujoco model="jaxdmp_walker5">
  <compiler angle="radian" autolimits="true"/>
  <!-- MuJoCo's default solver settings (the reference); jaxdmp_envs.common.tune() makes
       the fast ones that the MJX environment uses. -->
  <option timestep="0.005"/>
  <visual>
    <global offwidth="640" offheight="480"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1=".2 .3 .4" rgb2=".1 .15 .2" width="512" height="512"/>
    <material name="grid" texture="grid" texrepeat="40 40" reflectance=".1"/>
    <material name="body" rgba=".8 .6 .4 1"/>
    <material name="left" rgba=".3 .5 .8 1"/>
    <material name="right" rgba=".8 .3 .3 1"/>
  </asset>
  <default>
    <joint type="hinge" axis="0 -1 0" armature="0.0" damping="0.0" limited="true"/>
    <geom contype="0" conaffinity="0" condim="3" friction="1.0 0.005 0.0001"/>
    <position ctrllimited="true" forcelimited="true" forcerange="-150 150"/>
  </default>
  <worldbody>
    <light pos="0 -3 4" dir="0 1 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="grid"/>
    <body name="torso" pos="0 0 0.82">
      <camera name="side" pos="0 -3.2 0.1" xyaxes="1 0 0 0 0 1" mode="trackcom"/>
      <joint name="root_x" type="slide" axis="1 0 0" limited="false"/>
      <joint name="root_z" type="slide" axis="0 0 1" limited="false"/>
      <joint name="root_pitch" type="hinge" axis="0 -1 0" limited="false"/>
      <inertial pos="0 0 0.24" mass="12" diaginertia="1.33 1.33 0.05"/>
      <geom name="torso" type="capsule" fromto="0 0 0 0 0 0.625" size="0.06" material="body" mass="0"/>
      <body name="thigh_left" pos="0 0.08 0">
        <joint name="hip_left" range="-0.3416 1.5584"/>
        <inertial pos="0 0 -0.11" mass="6.8" diaginertia="0.47 0.47 0.02"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.4" size="0.045" material="left" mass="0"/>
        <body name="shank_left" pos="0 0 -0.4">
          <joint name="knee_left" range="-2.6 0"/>
          <inertial pos="0 0 -0.24" mass="3.2" diaginertia="0.2 0.2 0.01"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.4" size="0.035" material="left" mass="0"/>
          <geom name="foot_left" type="sphere" pos="0 0 -0.2" size="0.2" rgba="0 0 0 0" mass="0"/>
          <geom name="sole_left" type="capsule" fromto="-0.06 0 -0.39 0.08 0 -0.39" size="0.015" material="left" mass="0"/>
        </body>
      </body>
      <body name="thigh_right" pos="0 -0.08 0">
        <joint name="hip_right" range="-0.3416 1.5584"/>
        <inertial pos="0 0 -0.11" mass="6.8" diaginertia="0.47 0.47 0.02"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.4" size="0.045" material="right" mass="0"/>
        <body name="shank_right" pos="0 0 -0.4">
          <joint name="knee_right" range="-2.6 0"/>
          <inertial pos="0 0 -0.24" mass="3.2" diaginertia="0.2 0.2 0.01"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.4" size="0.035" material="right" mass="0"/>
          <geom name="foot_right" type="sphere" pos="0 0 -0.2" size="0.2" rgba="0 0 0 0" mass="0"/>
          <geom name="sole_right" type="capsule" fromto="-0.06 0 -0.39 0.08 0 -0.39" size="0.015" material="right" mass="0"/>
        </body>
      </body>
    </body>
  </worldbody>
  <contact>
    <pair name="foot_left_floor" geom1="foot_left" geom2="floor"/>
    <pair name="foot_right_floor" geom1="foot_right" geom2="floor"/>
  </contact>
  <actuator>
    <!-- Table II order: hip 1, hip 2, knee 1, knee 2 -->
    <position name="hip_left" joint="hip_left" kp="632.5" kv="14.5" ctrlrange="-0.3416 1.5584"/>
    <position name="hip_right" joint="hip_right" kp="885.6" kv="13.2" ctrlrange="-0.3416 1.5584"/>
    <position name="knee_left" joint="knee_left" kp="463.4" kv="38.6" ctrlrange="-2.6 0"/>
    <position name="knee_right" joint="knee_right" kp="643.7" kv="40.6" ctrlrange="-2.6 0"/>
  </actuator>
  <!-- What an episode records besides qpos (jaxdmp_envs.common.Episode): the feet's
       contact-sphere centres and the centre of mass. -->
  <sensor>
    <framepos name="foot_left" objtype="geom" objname="foot_left"/>
    <framepos name="foot_right" objtype="geom" objname="foot_right"/>
    <subtreecom name="com" body="torso"/>
  </sensor>
</mujoco>
