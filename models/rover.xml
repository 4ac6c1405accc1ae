<!--
  landsite rover: a 15 kg four-wheel skid-steer ground robot (Clearpath
  Jackal class) that carries the payload from the landing site to the goal,
  the seed paper's ground robot. The vehicle only (no ground, no lights);
  scenes include or attach it. Parameters and their reasoning: models/README.md.

  Frames: body x forward, y left, z up (FLU); the root body origin is the
  centre of the four wheel axles. Each side's two wheels are chained and
  share one motor (on a fixed tendon), so it steers like a differential
  drive whose wheels scrub sideways in a turn. Every rover geom is in
  geomgroup 3 with the quadrotor's: the lidar masks both, the video draws both.
-->
<mujoco model="landsite_rover">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast"/>

  <default>
    <default class="rover">
      <geom group="3" material="rover_body" solref="0.01 1" solimp="0.9 0.95 0.001"/>
      <site group="3"/>
      <!-- Side speed servo on the tendon (rad/s of the wheels): torque = kv (ctrl - speed),
           within the motor's 8 N m (4 N m a wheel: a 15 deg climb needs about 1 N m). -->
      <velocity kv="4" ctrlrange="-20 20" forcerange="-8 8"/>
      <default class="rover_wheel">
        <!-- A wheel collides as a sphere of its radius: one contact point that rolls
             smoothly over height fields and edges (a cylinder's single convex contact
             rocks and loses grip on a ramp); the tyre drawn is a cylinder. -->
        <geom type="sphere" size="0.1" friction="1.0 0.02 0.002" rgba="0 0 0 0" mass="0.8"/>
        <joint type="hinge" axis="0 1 0" damping="0.02" armature="0.01"/>
        <default class="rover_tyre">
          <geom type="cylinder" size="0.1 0.03" contype="0" conaffinity="0" density="0" mass="0"
                material="rover_tyre" quat="0.70710678 0.70710678 0 0"/>
        </default>
      </default>
      <default class="rover_visual">
        <geom contype="0" conaffinity="0" density="0"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="rover_body" rgba="0.95 0.55 0.1 1"/>
    <material name="rover_tyre" rgba="0.1 0.1 0.1 1"/>
    <material name="rover_payload" rgba="0.85 0.85 0.8 1"/>
  </asset>

  <worldbody>
    <body name="rover" pos="0 0 0.1" childclass="rover">
      <freejoint name="rover"/>
      <geom name="chassis" type="box" size="0.25 0.17 0.07" pos="0 0 0.04" mass="11.8"/>
      <geom name="payload" class="rover_visual" type="box" size="0.12 0.1 0.06" pos="-0.05 0 0.17"
            material="rover_payload"/>
      <geom name="mast" class="rover_visual" type="cylinder" size="0.012 0.2" pos="0.18 0 0.31"/>
      <site name="centre" pos="0 0 0"/>
      <body name="wheel_fl" pos="0.16 0.225 0">
        <joint name="wheel_fl" class="rover_wheel"/>
        <geom name="wheel_fl" class="rover_wheel"/>
        <geom name="tyre_fl" class="rover_tyre"/>
      </body>
      <body name="wheel_rl" pos="-0.16 0.225 0">
        <joint name="wheel_rl" class="rover_wheel"/>
        <geom name="wheel_rl" class="rover_wheel"/>
        <geom name="tyre_rl" class="rover_tyre"/>
      </body>
      <body name="wheel_fr" pos="0.16 -0.225 0">
        <joint name="wheel_fr" class="rover_wheel"/>
        <geom name="wheel_fr" class="rover_wheel"/>
        <geom name="tyre_fr" class="rover_tyre"/>
      </body>
      <body name="wheel_rr" pos="-0.16 -0.225 0">
        <joint name="wheel_rr" class="rover_wheel"/>
        <geom name="wheel_rr" class="rover_wheel"/>
        <geom name="tyre_rr" class="rover_tyre"/>
      </body>
    </body>
  </worldbody>

  <tendon>
    <fixed name="left">
      <joint joint="wheel_fl" coef="0.5"/>
      <joint joint="wheel_rl" coef="0.5"/>
    </fixed>
    <fixed name="right">
      <joint joint="wheel_fr" coef="0.5"/>
      <joint joint="wheel_rr" coef="0.5"/>
    </fixed>
  </tendon>

  <equality>
    <!-- A side's wheels are chained: without it they could spin against each other
         (the tendon holds only their mean) and the rover would slide instead of turning. -->
    <joint name="chain_left" joint1="wheel_rl" joint2="wheel_fl" polycoef="0 1 0 0 0"/>
    <joint name="chain_right" joint1="wheel_rr" joint2="wheel_fr" polycoef="0 1 0 0 0"/>
  </equality>

  <actuator>
    <!-- Mean wheel speed of a side, rad/s: 20 rad/s x 0.1 m = 2 m/s top speed. -->
    <velocity name="left" class="rover" tendon="left"/>
    <velocity name="right" class="rover" tendon="right"/>
  </actuator>

  <keyframe>
    <!-- Standing on flat ground at z = 0 (axles at the wheel radius), wheels still. -->
    <key name="home" qpos="0 0 0.1 1 0 0 0 0 0 0 0" ctrl="0 0"/>
  </keyframe>
</mujoco>
