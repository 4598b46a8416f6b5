<!--
  jaxdmp cat-sized quadruped, after the Oncilla robot (Sproewitz et al., "Oncilla robot:
  a versatile open-source quadruped research robot with compliant pantograph legs",
  Front. Robot. AI 5:67, 2018: a large-cat-sized robot of 5.1 kg).

  Our model (a rigid-link stand-in; the Oncilla's pantograph legs are not modelled):
    trunk   box 0.40 x 0.16 x 0.05 m, 3.9 kg; hips at x = +-0.18 m, y = +-0.08 m
    per leg 0.30 kg: hip ab/adduction block 0.10 kg, thigh 0.11 m and 0.12 kg,
            shank 0.11 m and 0.08 kg ending in a foot sphere of radius 0.012 m
    total   5.1 kg; standing (hip 0.5 rad, knee -1.0 rad) the trunk is at 0.205 m
  Joints per leg: hip_abad (about +x, ab/adduction), hip (about -y, pro/retraction:
  a positive angle swings the leg forward) and knee (about -y; it bends at negative
  angles, the shank turning back, so all four knees point forward like the Oncilla's).
  Joint order: LF, RF, LH, RH legs (left/right, fore/hind), each abad, hip, knee.
  Actuators: PD position servos, k_pos = 8 N m/rad, k_vel = 0.2 N m s/rad, torque
  limit 2.5 N m (small geared DC motors); armature 0.002 kg m^2 stands for the
  gearbox's reflected rotor inertia. Integrator implicitfast, so the servos' damping is
  integrated implicitly at the 5 ms step. Only the four feet touch the floor (explicit
  pairs).
-->
<mujoco model="jaxdmp_quadruped">
  <compiler angle="radian" autolimits="true"/>
  <!-- MuJoCo's default solver settings (the reference); jaxdmp_envs.common.tune() makes
       the fast ones that the MJX environment uses. -->
  <option timestep="0.005" integrator="implicitfast"/>
  <visual>
    <global offwidth="640" offheight="480"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1=".2 .3 .4" rgb2=".1 .15 .2" width="512" height="512"/>
    <material name="grid" texture="grid" texrepeat="60 60" reflectance=".1"/>
    <material name="body" rgba=".8 .6 .4 1"/>
    <material name="left" rgba=".3 .5 .8 1"/>
    <material name="right" rgba=".8 .3 .3 1"/>
  </asset>
  <default>
    <joint type="hinge" axis="0 -1 0" armature="0.002" damping="0.0" limited="true"/>
    <geom contype="0" conaffinity="0" condim="3" friction="1.0 0.005 0.0001"/>
    <position ctrllimited="true" forcelimited="true" forcerange="-10 10" kp="40" kv="0.8"/>
    <default class="abad">
      <joint axis="1 0 0" range="-0.5 0.5"/>
      <position ctrlrange="-0.5 0.5"/>
    </default>
    <default class="hip">
      <joint range="-1.0 1.6"/>
      <position ctrlrange="-1.0 1.6"/>
    </default>
    <default class="knee">
      <joint range="-2.4 0.0"/>
      <position ctrlrange="-2.4 0.0"/>
    </default>
  </default>
  <worldbody>
    <light pos="0 -2 3" dir="0 1 -1.5" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="grid"/>
    <body name="trunk" pos="0 0 0.24">
      <camera name="side" pos="0.1 -1.1 0.25" xyaxes="1 0 0 0 0.2 1" mode="trackcom"/>
      <freejoint name="root"/>
      <geom name="trunk" type="box" size="0.2 0.08 0.025" material="body" mass="3.9"/>
      <geom type="box" pos="0.21 0 0.03" size="0.03 0.035 0.03" material="body" mass="0"/>
      <body name="LF_abad" pos="0.18 0.08 0">
        <joint name="LF_abad" class="abad"/>
        <geom type="cylinder" fromto="-0.02 0.01 0 0.02 0.01 0" size="0.02" material="left" mass="0.1"/>
        <body name="LF_thigh" pos="0 0.02 0">
          <joint name="LF_hip" class="hip"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.13" size="0.012" material="left" mass="0.12"/>
          <body name="LF_shank" pos="0 0 -0.13">
            <joint name="LF_knee" class="knee"/>
            <geom type="capsule" fromto="0 0 0 0 0 -0.13" size="0.009" material="left" mass="0.08"/>
            <geom name="LF_foot" type="sphere" pos="0 0 -0.13" size="0.012" material="left" mass="0"/>
          </body>
        </body>
      </body>
      <body name="RF_abad" pos="0.18 -0.08 0">
        <joint name="RF_abad" class="abad"/>
        <geom type="cylinder" fromto="-0.02 -0.01 0 0.02 -0.01 0" size="0.02" material="right" mass="0.1"/>
        <body name="RF_thigh" pos="0 -0.02 0">
          <joint name="RF_hip" class="hip"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.13" size="0.012" material="right" mass="0.12"/>
          <body name="RF_shank" pos="0 0 -0.13">
            <joint name="RF_knee" class="knee"/>
            <geom type="capsule" fromto="0 0 0 0 0 -0.13" size="0.009" material="right" mass="0.08"/>
            <geom name="RF_foot" type="sphere" pos="0 0 -0.13" size="0.012" material="right" mass="0"/>
          </body>
        </body>
      </body>
      <body name="LH_abad" pos="-0.18 0.08 0">
        <joint name="LH_abad" class="abad"/>
        <geom type="cylinder" fromto="-0.02 0.01 0 0.02 0.01 0" size="0.02" material="left" mass="0.1"/>
        <body name="LH_thigh" pos="0 0.02 0">
          <joint name="LH_hip" class="hip"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.13" size="0.012" material="left" mass="0.12"/>
          <body name="LH_shank" pos="0 0 -0.13">
            <joint name="LH_knee" class="knee"/>
            <geom type="capsule" fromto="0 0 0 0 0 -0.13" size="0.009" material="left" mass="0.08"/>
            <geom name="LH_foot" type="sphere" pos="0 0 -0.13" size="0.012" material="left" mass="0"/>
          </body>
        </body>
      </body>
      <body name="RH_abad" pos="-0.18 -0.08 0">
        <joint name="RH_abad" class="abad"/>
        <geom type="cylinder" fromto="-0.02 -0.01 0 0.02 -0.01 0" size="0.02" material="right" mass="0.1"/>
        <body name="RH_thigh" pos="0 -0.02 0">
          <joint name="RH_hip" class="hip"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.13" size="0.012" material="right" mass="0.12"/>
          <body name="RH_shank" pos="0 0 -0.13">
            <joint name="RH_knee" class="knee"/>
            <geom type="capsule" fromto="0 0 0 0 0 -0.13" size="0.009" material="right" mass="0.08"/>
            <geom name="RH_foot" type="sphere" pos="0 0 -0.13" size="0.012" material="right" mass="0"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <contact>
    <pair geom1="LF_foot" geom2="floor"/>
    <pair geom1="RF_foot" geom2="floor"/>
    <pair geom1="LH_foot" geom2="floor"/>
    <pair geom1="RH_foot" geom2="floor"/>
  </contact>
  <actuator>
    <position name="LF_abad" joint="LF_abad" class="abad"/>
    <position name="LF_hip" joint="LF_hip" class="hip"/>
    <position name="LF_knee" joint="LF_knee" class="knee"/>
    <position name="RF_abad" joint="RF_abad" class="abad"/>
    <position name="RF_hip" joint="RF_hip" class="hip"/>
    <position name="RF_knee" joint="RF_knee" class="knee"/>
    <position name="LH_abad" joint="LH_abad" class="abad"/>
    <position name="LH_hip" joint="LH_hip" class="hip"/>
    <position name="LH_knee" joint="LH_knee" class="knee"/>
    <position name="RH_abad" joint="RH_abad" class="abad"/>
    <position name="RH_hip" joint="RH_hip" class="hip"/>
    <position name="RH_knee" joint="RH_knee" class="knee"/>
  </actuator>
  <!-- What an episode records besides qpos (jaxdmp_envs.common.Episode): the feet's
       sphere centres, the centre of mass and the trunk's up axis. -->
  <sensor>
    <framepos name="LF_foot" objtype="geom" objname="LF_foot"/>
    <framepos name="RF_foot" objtype="geom" objname="RF_foot"/>
    <framepos name="LH_foot" objtype="geom" objname="LH_foot"/>
    <framepos name="RH_foot" objtype="geom" objname="RH_foot"/>
    <subtreecom name="com" body="trunk"/>
    <framezaxis name="trunk_up" objtype="xbody" objname="trunk"/>
  </sensor>
</mujoco>
