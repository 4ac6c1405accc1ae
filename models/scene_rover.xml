<!-- Test scene: the rover on a flat ground plane (z = 0) with a 15 deg ramp ahead. -->
<mujoco model="landsite_scene_rover">
  <include file="rover.xml"/>

  <statistic center="0 0 0.2" extent="4"/>

  <asset>
    <texture type="2d" name="groundplane" builtin="checker" mark="edge" rgb1="0.3 0.35 0.3"
             rgb2="0.25 0.3 0.25" markrgb="0.8 0.8 0.8" width="300" height="300"/>
    <material name="groundplane" texture="groundplane" texuniform="true" texrepeat="5 5" reflectance="0"/>
  </asset>

  <worldbody>
    <light pos="0 0 6" dir="0 0 -1" directional="true"/>
    <geom name="ground" type="plane" size="0 0 0.05" material="groundplane" friction="1.0 0.01 0.001"/>
    <!-- rises 15 deg from x = 3 m -->
    <geom name="ramp" type="box" size="2 1.5 0.05" pos="4.93 0 0.47" euler="0 -0.2618 0"
          material="groundplane" friction="1.0 0.01 0.001"/>
  </worldbody>
</mujoco>
