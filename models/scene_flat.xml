<!-- Test scene: the quadrotor over a flat ground plane (z = 0). -->
<mujoco model="landsite_scene_flat">
  <include file="quadrotor.xml"/>

  <statistic center="0 0 0.5" extent="4"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="120" elevation="-20"/>
  </visual>

  <asset>
    <texture type="2d" name="groundplane" builtin="checker" mark="edge" rgb1="0.3 0.35 0.3"
             rgb2="0.25 0.3 0.25" markrgb="0.8 0.8 0.8" width="300" height="300"/>
    <material name="groundplane" texture="groundplane" texuniform="true" texrepeat="5 5" reflectance="0"/>
  </asset>

  <worldbody>
    <light pos="0 0 6" dir="0 0 -1" directional="true"/>
    <geom name="ground" type="plane" size="0 0 0.05" material="groundplane"/>
  </worldbody>
</mujoco>
