<!--
  jaxdmp dog: a 12-joint quadruped of a small commercial robot dog's published size
  (a Unitree Go1-class machine): about 15 kg, 0.39 m between the front and the rear
  hips, 0.21 m thigh and calf, three joints a leg and position servos of 23.7 N m.

  Written in the conventions of public robot models (MuJoCo Menagerie's quadrupeds):
  a free-joint root, position servos as <position>, a "home" keyframe, no sensors, no
  floor. jaxdmp loads it through jaxdmp_envs.Robot.from_mjcf, which adds the floor,
  a camera and the sensors that its metrics read, without editing this file.

    trunk  box 0.38 x 0.12 x 0.10 m, 7.4 kg; hips at x = +-0.195 m, y = +-0.047 m
    leg    1.9 kg: hip block 0.7 kg, thigh 0.21 m and 1.0 kg (lateral offset 0.08 m),
           calf 0.21 m and 0.2 kg ending in a foot sphere of radius 0.02 m
  Joints per leg: abduction (about +x), hip (about +y: a positive angle swings the
  foot back) and knee (about +y, bends at negative angles: the knees point back).
  Only the feet collide, with the floor.
-->
<mujoco model="jaxdmp_dog">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.005" integrator="implicitfast"/>
  <visual>
    <global offwidth="640" offheight="480"/>
  </visual>
  <default>
    <default class="dog">
      <joint axis="0 1 0" armature="0.01" damping="0.1"/>
      <geom contype="0" conaffinity="0" rgba=".75 .75 .8 1"/>
      <position kp="60" kv="1.5" forcerange="-23.7 23.7" inheritrange="1"/>
      <default class="abduction">
        <joint axis="1 0 0" range="-0.8 0.8"/>
      </default>
      <default class="hip">
        <joint range="-1.2 3.0"/>
      </default>
      <default class="knee">
        <joint range="-2.7 -0.8"/>
      </default>
      <default class="foot">
        <geom type="sphere" size="0.02" contype="1" conaffinity="0" condim="3"
              friction="0.8 0.02 0.01" mass="0" rgba=".1 .1 .1 1"/>
      </default>
    </default>
  </default>
  <worldbody>
    <body name="trunk" pos="0 0 0.32" childclass="dog">
      <freejoint name="root"/>
      <geom type="box" size="0.19 0.06 0.05" mass="7.4"/>
      <geom type="box" pos="0.21 0 0.02" size="0.03 0.04 0.03" mass="0" rgba=".2 .2 .2 1"/>
      <body name="FL_hip" pos="0.195 0.047 0">
        <joint name="FL_abduction" class="abduction"/>
        <geom type="cylinder" fromto="-0.04 0.02 0 0.04 0.02 0" size="0.04" mass="0.7"/>
        <body name="FL_thigh" pos="0 0.08 0">
          <joint name="FL_hip" class="hip"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.21" size="0.022" mass="1.0"/>
          <body name="FL_calf" pos="0 0 -0.21">
            <joint name="FL_knee" class="knee"/>
            <geom type="capsule" fromto="0 0 0 0 0 -0.19" size="0.012" mass="0.2"/>
            <geom name="FL_foot" class="foot" pos="0 0 -0.21"/>
          </body>
        </body>
      </body>
      <body name="FR_hip" pos="0.195 -0.047 0">
        <joint name="FR_abduction" class="abduction"/>
        <geom type="cylinder" fromto="-0.04 -0.02 0 0.04 -0.02 0" size="0.04" mass="0.7"/>
        <body name="FR_thigh" pos="0 -0.08 0">
          <joint name="FR_hip" class="hip"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.21" size="0.022" mass="1.0"/>
          <body name="FR_calf" pos="0 0 -0.21">
            <joint name="FR_knee" class="knee"/>
            <geom type="capsule" fromto="0 0 0 0 0 -0.19" size="0.012" mass="0.2"/>
            <geom name="FR_foot" class="foot" pos="0 0 -0.21"/>
          </body>
        </body>
      </body>
      <body name="RL_hip" pos="-0.195 0.047 0">
        <joint name="RL_abduction" class="abduction"/>
        <geom type="cylinder" fromto="-0.04 0.02 0 0.04 0.02 0" size="0.04" mass="0.7"/>
        <body name="RL_thigh" pos="0 0.08 0">
          <joint name="RL_hip" class="hip"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.21" size="0.022" mass="1.0"/>
          <body name="RL_calf" pos="0 0 -0.21">
            <joint name="RL_knee" class="knee"/>
            <geom type="capsule" fromto="0 0 0 0 0 -0.19" size="0.012" mass="0.2"/>
            <geom name="RL_foot" class="foot" pos="0 0 -0.21"/>
          </body>
        </body>
      </body>
      <body name="RR_hip" pos="-0.195 -0.047 0">
        <joint name="RR_abduction" class="abduction"/>
        <geom type="cylinder" fromto="-0.04 -0.02 0 0.04 -0.02 0" size="0.04" mass="0.7"/>
        <body name="RR_thigh" pos="0 -0.08 0">
          <joint name="RR_hip" class="hip"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.21" size="0.022" mass="1.0"/>
          <body name="RR_calf" pos="0 0 -0.21">
            <joint name="RR_knee" class="knee"/>
            <geom type="capsule" fromto="0 0 0 0 0 -0.19" size="0.012" mass="0.2"/>
            <geom name="RR_foot" class="foot" pos="0 0 -0.21"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <position name="FL_abduction" joint="FL_abduction" class="dog"/>
    <position name="FL_hip" joint="FL_hip" class="dog"/>
    <position name="FL_knee" joint="FL_knee" class="dog"/>
    <position name="FR_abduction" joint="FR_abduction" class="dog"/>
    <position name="FR_hip" joint="FR_hip" class="dog"/>
    <position name="FR_knee" joint="FR_knee" class="dog"/>
    <position name="RL_abduction" joint="RL_abduction" class="dog"/>
    <position name="RL_hip" joint="RL_hip" class="dog"/>
    <position name="RL_knee" joint="RL_knee" class="dog"/>
    <position name="RR_abduction" joint="RR_abduction" class="dog"/>
    <position name="RR_hip" joint="RR_hip" class="dog"/>
    <position name="RR_knee" joint="RR_knee" class="dog"/>
  </actuator>
  <keyframe>
    <key name="home" qpos="0 0 0.313 1 0 0 0  0 0.8 -1.6  0 0.8 -1.6  0 0.8 -1.6  0 0.8 -1.6"
         ctrl="0 0.8 -1.6  0 0.8 -1.6  0 0.8 -1.6  0 0.8 -1.6"/>
  </keyframe>
</mujoco>
