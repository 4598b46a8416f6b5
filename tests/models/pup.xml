<!--
  A 12-joint quadruped for the tests, written the way public robot files are (MuJoCo
  Menagerie's legged robots), with the parts the project's dog lacks:
  - nested default classes, and the servos as <general> with an affine bias, set by class;
  - the actuators in another order than the joints (FR, FL, RR, RL against FL, FR, RL, RR);
  - a collision geom on every link (a box and a sphere on the trunk, two capsules and a
    box on each leg), so that MJX has many more contact pairs than the feet's;
  - sphere feet with condim 6 and a higher priority than the floor;
  - an IMU site with its own sensors, and a home keyframe with ctrl.
    trunk 7 kg, 0.4 m between the fore and hind hips; thigh and calf 0.2 m
-->
<mujoco model="pup">
  <compiler angle="radian" autolimits="true"/>
  <option cone="pyramidal" impratio="10"/>
  <default>
    <default class="pup">
      <geom friction="0.7" condim="1" rgba=".6 .6 .65 1"/>
      <joint axis="0 1 0" damping="1.5" armature="0.01"/>
      <general forcerange="-20 20" biastype="affine" gainprm="40" biasprm="0 -40 -1"/>
      <default class="abad">
        <joint axis="1 0 0" range="-0.8 0.8"/>
        <general ctrlrange="-0.75 0.75"/>
      </default>
      <default class="fore_hip">
        <joint range="-1.2 3.0"/>
        <general ctrlrange="-1.1 2.9"/>
      </default>
      <default class="hind_hip">
        <joint range="-0.6 4.0"/>
        <general ctrlrange="-0.5 3.9"/>
      </default>
      <default class="knee">
        <joint range="-2.6 -0.9"/>
        <general ctrlrange="-2.5 -0.95"/>
      </default>
      <default class="link">
        <geom group="3"/>
      </default>
      <default class="paw">
        <geom type="sphere" size="0.02" pos="0 0 -0.2" priority="1" condim="6"
              friction="0.9 0.02 0.01" rgba=".2 .2 .2 1"/>
      </default>
    </default>
  </default>
  <worldbody>
    <body name="trunk" pos="0 0 0.4" childclass="pup">
      <inertial pos="0.01 0 0" mass="7" diaginertia="0.03 0.09 0.1"/>
      <freejoint/>
      <geom type="box" size="0.22 0.06 0.05" class="link"/>
      <geom type="sphere" size="0.05" pos="0.25 0 0.03" class="link"/>
      <site name="imu"/>
      <body name="FL_hip" pos="0.2 0.05 0">
        <inertial pos="0 0.01 0" mass="0.6" diaginertia="0.0008 0.0006 0.0005"/>
        <joint name="FL_abad" class="abad"/>
        <geom type="capsule" size="0.035 0.02" pos="0 0.06 0" zaxis="0 1 0" class="link"/>
        <body name="FL_thigh" pos="0 0.09 0">
          <inertial pos="0 0 -0.05" mass="1.0" diaginertia="0.005 0.005 0.001"/>
          <joint name="FL_hip" class="fore_hip"/>
          <geom type="box" size="0.02 0.015 0.08" pos="0 0 -0.1" class="link"/>
          <body name="FL_calf" pos="0 0 -0.2">
            <inertial pos="0 0 -0.1" mass="0.25" diaginertia="0.0012 0.0012 0.00005"/>
            <joint name="FL_knee" class="knee"/>
            <geom type="capsule" size="0.012" fromto="0 0 -0.02 0 0 -0.16" class="link"/>
            <geom name="FL" class="paw"/>
            <site name="FL_paw" pos="0 0 -0.2"/>
          </body>
        </body>
      </body>
      <body name="FR_hip" pos="0.2 -0.05 0">
        <inertial pos="0 -0.01 0" mass="0.6" diaginertia="0.0008 0.0006 0.0005"/>
        <joint name="FR_abad" class="abad"/>
        <geom type="capsule" size="0.035 0.02" pos="0 -0.06 0" zaxis="0 1 0" class="link"/>
        <body name="FR_thigh" pos="0 -0.09 0">
          <inertial pos="0 0 -0.05" mass="1.0" diaginertia="0.005 0.005 0.001"/>
          <joint name="FR_hip" class="fore_hip"/>
          <geom type="box" size="0.02 0.015 0.08" pos="0 0 -0.1" class="link"/>
          <body name="FR_calf" pos="0 0 -0.2">
            <inertial pos="0 0 -0.1" mass="0.25" diaginertia="0.0012 0.0012 0.00005"/>
            <joint name="FR_knee" class="knee"/>
            <geom type="capsule" size="0.012" fromto="0 0 -0.02 0 0 -0.16" class="link"/>
            <geom name="FR" class="paw"/>
            <site name="FR_paw" pos="0 0 -0.2"/>
          </body>
        </body>
      </body>
      <body name="RL_hip" pos="-0.2 0.05 0">
        <inertial pos="0 0.01 0" mass="0.6" diaginertia="0.0008 0.0006 0.0005"/>
        <joint name="RL_abad" class="abad"/>
        <geom type="capsule" size="0.035 0.02" pos="0 0.06 0" zaxis="0 1 0" class="link"/>
        <body name="RL_thigh" pos="0 0.09 0">
          <inertial pos="0 0 -0.05" mass="1.0" diaginertia="0.005 0.005 0.001"/>
          <joint name="RL_hip" class="hind_hip"/>
          <geom type="box" size="0.02 0.015 0.08" pos="0 0 -0.1" class="link"/>
          <body name="RL_calf" pos="0 0 -0.2">
            <inertial pos="0 0 -0.1" mass="0.25" diaginertia="0.0012 0.0012 0.00005"/>
            <joint name="RL_knee" class="knee"/>
            <geom type="capsule" size="0.012" fromto="0 0 -0.02 0 0 -0.16" class="link"/>
            <geom name="RL" class="paw"/>
            <site name="RL_paw" pos="0 0 -0.2"/>
          </body>
        </body>
      </body>
      <body name="RR_hip" pos="-0.2 -0.05 0">
        <inertial pos="0 -0.01 0" mass="0.6" diaginertia="0.0008 0.0006 0.0005"/>
        <joint name="RR_abad" class="abad"/>
        <geom type="capsule" size="0.035 0.02" pos="0 -0.06 0" zaxis="0 1 0" class="link"/>
        <body name="RR_thigh" pos="0 -0.09 0">
          <inertial pos="0 0 -0.05" mass="1.0" diaginertia="0.005 0.005 0.001"/>
          <joint name="RR_hip" class="hind_hip"/>
          <geom type="box" size="0.02 0.015 0.08" pos="0 0 -0.1" class="link"/>
          <body name="RR_calf" pos="0 0 -0.2">
            <inertial pos="0 0 -0.1" mass="0.25" diaginertia="0.0012 0.0012 0.00005"/>
            <joint name="RR_knee" class="knee"/>
            <geom type="capsule" size="0.012" fromto="0 0 -0.02 0 0 -0.16" class="link"/>
            <geom name="RR" class="paw"/>
            <site name="RR_paw" pos="0 0 -0.2"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <general class="abad" name="FR_abad" joint="FR_abad"/>
    <general class="fore_hip" name="FR_hip" joint="FR_hip"/>
    <general class="knee" name="FR_knee" joint="FR_knee"/>
    <general class="abad" name="FL_abad" joint="FL_abad"/>
    <general class="fore_hip" name="FL_hip" joint="FL_hip"/>
    <general class="knee" name="FL_knee" joint="FL_knee"/>
    <general class="abad" name="RR_abad" joint="RR_abad"/>
    <general class="hind_hip" name="RR_hip" joint="RR_hip"/>
    <general class="knee" name="RR_knee" joint="RR_knee"/>
    <general class="abad" name="RL_abad" joint="RL_abad"/>
    <general class="hind_hip" name="RL_hip" joint="RL_hip"/>
    <general class="knee" name="RL_knee" joint="RL_knee"/>
  </actuator>
  <sensor>
    <gyro site="imu" name="gyro"/>
    <accelerometer site="imu" name="accelerometer"/>
    <framequat objtype="site" objname="imu" name="orientation"/>
  </sensor>
  <keyframe>
    <key name="home" qpos="0 0 0.3 1 0 0 0 0 0.8 -1.6 0 0.8 -1.6 0 0.8 -1.6 0 0.8 -1.6" ctrl="0 0.8 -1.6 0 0.8 -1.6 0 0.8 -1.6 0 0.8 -1.6"/>
  </keyframe>
</mujoco>
