<!--
  landsite quadrotor: a 1.5 kg, 450 mm quad-X carrying a 2D scanning lidar.
  The vehicle only (no ground, no lights); scenes include or attach it.
  Parameters, their sources and the reasoning behind them: models/README.md.

  Frames: body x forward, y left, z up (FLU); the root body origin is the
  centre of mass. Rotor numbering and spin follow PX4's quad-X:
    rotor0 front-right  CCW   rotor2 front-left  CW
    rotor1 rear-left    CCW   rotor3 rear-right  CW
  A CCW rotor (seen from above) pushes the airframe clockwise, hence the
  negative yaw gear; same-direction rotors sit on the diagonals.
  Every vehicle geom is in geomgroup 3 so the lidar can mask the vehicle.
-->
<mujoco model="landsite_quadrotor">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast"/>

  <default>
    <default class="quadrotor">
      <geom group="3" material="frame"/>
      <site group="3"/>
      <!-- Thrust in N along the rotor site's z; yaw reaction torque = k_m * thrust,
           k_m = 0.016 m. First-order motor/ESC lag, tau = 0.03 s. -->
      <general dyntype="filter" dynprm="0.03" gaintype="fixed" gainprm="1" biastype="none"
               ctrlrange="0 9.0" actrange="0 9.0"/>
      <default class="visual">
        <geom contype="0" conaffinity="0" density="0"/>
      </default>
      <default class="collision">
        <geom density="0" friction="0.9 0.01 0.001" solref="0.01 1" solimp="0.9 0.95 0.001"/>
        <default class="foot">
          <geom type="sphere" size="0.02" material="foot" friction="1.0 0.02 0.002"/>
        </default>
      </default>
    </default>
  </default>

  <asset>
    <material name="frame" rgba="0.15 0.15 0.17 1"/>
    <material name="arm" rgba="0.25 0.25 0.28 1"/>
    <material name="prop_ccw" rgba="0.85 0.85 0.88 0.55"/>
    <material name="prop_cw" rgba="0.9 0.35 0.1 0.55"/>
    <material name="foot" rgba="0.1 0.1 0.1 1"/>
    <material name="lidar" rgba="0.9 0.5 0.1 1"/>
  </asset>

  <worldbody>
    <body name="quadrotor" pos="0 0 1" childclass="quadrotor">
      <freejoint name="quadrotor"/>
      <!-- Explicit inertia from the component build-up in models/README.md;
           the geoms below are massless shape. -->
      <inertial pos="0 0 0" mass="1.5" diaginertia="0.0155 0.0185 0.0280"/>

      <!-- core: battery, flight controller, ESCs (also the belly for contact checks) -->
      <geom name="core" class="collision" type="box" size="0.08 0.06 0.03" material="frame"/>
      <geom name="arm0" class="collision" type="capsule" size="0.012" fromto="0 0 0.01  0.1591 -0.1591 0.02" material="arm"/>
      <geom name="arm1" class="collision" type="capsule" size="0.012" fromto="0 0 0.01 -0.1591  0.1591 0.02" material="arm"/>
      <geom name="arm2" class="collision" type="capsule" size="0.012" fromto="0 0 0.01  0.1591  0.1591 0.02" material="arm"/>
      <geom name="arm3" class="collision" type="capsule" size="0.012" fromto="0 0 0.01 -0.1591 -0.1591 0.02" material="arm"/>
      <!-- 10 inch propeller discs -->
      <geom name="prop0" class="collision" type="cylinder" size="0.127 0.004" pos=" 0.1591 -0.1591 0.035" material="prop_ccw"/>
      <geom name="prop1" class="collision" type="cylinder" size="0.127 0.004" pos="-0.1591  0.1591 0.035" material="prop_ccw"/>
      <geom name="prop2" class="collision" type="cylinder" size="0.127 0.004" pos=" 0.1591  0.1591 0.035" material="prop_cw"/>
      <geom name="prop3" class="collision" type="cylinder" size="0.127 0.004" pos="-0.1591 -0.1591 0.035" material="prop_cw"/>
      <!-- lidar housing (Hokuyo UTM-30LX size) under the nose -->
      <geom name="lidar_housing" class="visual" type="box" size="0.03 0.03 0.035" pos="0.1 0 -0.065" material="lidar"/>

      <!-- landing legs (shape only) and feet (the only parts meant to touch ground) -->
      <geom name="leg0" class="visual" type="capsule" size="0.008" fromto=" 0.07 -0.05 -0.03  0.15 -0.15 -0.19" material="arm"/>
      <geom name="leg1" class="visual" type="capsule" size="0.008" fromto="-0.07  0.05 -0.03 -0.15  0.15 -0.19" material="arm"/>
      <geom name="leg2" class="visual" type="capsule" size="0.008" fromto=" 0.07  0.05 -0.03  0.15  0.15 -0.19" material="arm"/>
      <geom name="leg3" class="visual" type="capsule" size="0.008" fromto="-0.07 -0.05 -0.03 -0.15 -0.15 -0.19" material="arm"/>
      <geom name="foot0" class="foot" pos=" 0.15 -0.15 -0.19"/>
      <geom name="foot1" class="foot" pos="-0.15  0.15 -0.19"/>
      <geom name="foot2" class="foot" pos=" 0.15  0.15 -0.19"/>
      <geom name="foot3" class="foot" pos="-0.15 -0.15 -0.19"/>

      <site name="imu" pos="0 0 0" size="0.01"/>
      <site name="rotor0" pos=" 0.1591 -0.1591 0.03" size="0.01"/>
      <site name="rotor1" pos="-0.1591  0.1591 0.03" size="0.01"/>
      <site name="rotor2" pos=" 0.1591  0.1591 0.03" size="0.01"/>
      <site name="rotor3" pos="-0.1591 -0.1591 0.03" size="0.01"/>
      <!-- Lidar optical centre. Site frame: x = body forward, y = body left,
           z = body up; the scan plane is the site's x-z plane (vertical,
           containing the flight direction), the scan centre ray points down
           (-z) and the 90 deg blind wedge faces up into the airframe. -->
      <site name="lidar" pos="0.1 0 -0.1" size="0.012"/>
    </body>
  </worldbody>

  <actuator>
    <general name="rotor0" class="quadrotor" site="rotor0" gear="0 0 1 0 0 -0.016"/>
    <general name="rotor1" class="quadrotor" site="rotor1" gear="0 0 1 0 0 -0.016"/>
    <general name="rotor2" class="quadrotor" site="rotor2" gear="0 0 1 0 0  0.016"/>
    <general name="rotor3" class="quadrotor" site="rotor3" gear="0 0 1 0 0  0.016"/>
  </actuator>

  <sensor>
    <gyro name="gyro" site="imu"/>
    <accelerometer name="accelerometer" site="imu"/>
    <framequat name="orientation" objtype="site" objname="imu"/>
    <framepos name="position" objtype="site" objname="imu"/>
    <framelinvel name="velocity" objtype="site" objname="imu"/>
  </sensor>

  <!-- hover: 1 m up, level, each rotor at m g / 4 = 1.5 * 9.81 / 4 N, motors spun up -->
  <keyframe>
    <key name="hover" qpos="0 0 1 1 0 0 0" ctrl="3.67875 3.67875 3.67875 3.67875"
         act="3.67875 3.67875 3.67875 3.67875"/>
  </keyframe>
</mujoco>
