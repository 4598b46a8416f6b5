<!--
  A planar biped with ankles and flat feet, for the tests: a robot from a file in a
  shape unlike the dog's. The root is planar (slide x, slide z, hinge y); the servos are
  written as <general> with an affine bias; the right leg's joints turn about -y, the
  left's about +y, so the same pose reads with opposite signs on the two legs.
    torso 10 kg; thigh and shin 0.4 m, 2 and 1.5 kg; foot box 0.2 x 0.08 x 0.04 m, 0.5 kg
-->
<mujoco model="test_biped">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.005" integrator="implicitfast"/>
  <default>
    <joint armature="0.02" damping="0.5"/>
    <geom contype="0" conaffinity="0" rgba=".7 .7 .75 1"/>
    <general gaintype="fixed" biastype="affine" gainprm="300" biasprm="0 -300 -12"
             forcerange="-150 150"/>
    <default class="foot">
      <geom type="box" size="0.1 0.04 0.02" contype="1" conaffinity="0" friction="0.9"
            mass="0.5" rgba=".2 .2 .2 1"/>
    </default>
  </default>
  <worldbody>
    <body name="torso" pos="0 0 0.9">
      <joint name="root_x" type="slide" axis="1 0 0"/>
      <joint name="root_z" type="slide" axis="0 0 1"/>
      <joint name="root_pitch" type="hinge" axis="0 1 0"/>
      <geom type="capsule" fromto="0 0 0 0 0 0.4" size="0.08" mass="10"/>
      <body name="thigh_l" pos="0 0.1 0">
        <joint name="hip_l" axis="0 1 0" range="-1.5 1.5"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.4" size="0.04" mass="2"/>
        <body name="shin_l" pos="0 0 -0.4">
          <joint name="knee_l" axis="0 1 0" range="0 2.5"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.4" size="0.03" mass="1.5"/>
          <body name="foot_l" pos="0 0 -0.4">
            <joint name="ankle_l" axis="0 1 0" range="-1 1"/>
            <geom name="sole_l" class="foot" pos="0.04 0 -0.02"/>
          </body>
        </body>
      </body>
      <body name="thigh_r" pos="0 -0.1 0">
        <joint name="hip_r" axis="0 -1 0" range="-1.5 1.5"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.4" size="0.04" mass="2"/>
        <body name="shin_r" pos="0 0 -0.4">
          <joint name="knee_r" axis="0 -1 0" range="-2.5 0"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.4" size="0.03" mass="1.5"/>
          <body name="foot_r" pos="0 0 -0.4">
            <joint name="ankle_r" axis="0 -1 0" range="-1 1"/>
            <geom name="sole_r" class="foot" pos="0.04 0 -0.02"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <general name="hip_l" joint="hip_l" ctrlrange="-1.5 1.5"/>
    <general name="knee_l" joint="knee_l" ctrlrange="0 2.5"/>
    <general name="ankle_l" joint="ankle_l" ctrlrange="-1 1"/>
    <general name="hip_r" joint="hip_r" ctrlrange="-1.5 1.5"/>
    <general name="knee_r" joint="knee_r" ctrlrange="-2.5 0"/>
    <general name="ankle_r" joint="ankle_r" ctrlrange="-1 1"/>
  </actuator>
  <keyframe>
    <key name="home" qpos="0 0 0  -0.3 0.6 -0.3  0.3 -0.6 0.3" ctrl="-0.3 0.6 -0.3  0.3 -0.6 0.3"/>
  </keyframe>
</mujoco>
