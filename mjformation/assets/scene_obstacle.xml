<!--
  The paper's arena: floor, lights, cameras and the box obstacle L = (1.4, 1.4, 1.4),
  U = (1.9, 2.5, 2.9) (m). Vehicles (quadrotor.xml) are attached by mjformation.world.build_world,
  one name prefix "quad{i}/" each. World frame z-up, metres. See README.md.
-->
<mujoco model="scene_obstacle">
  <compiler angle="radian" autolimits="true"/>
  <!-- The paper integrates with RK4; the time step is set by build_world (physics_step). -->
  <option integrator="RK4" timestep="0.002" gravity="0 0 -9.81"/>

  <visual>
    <global offwidth="1280" offheight="720" azimuth="-60" elevation="-25"/>
    <headlight ambient="0.3 0.3 0.3" diffuse="0.5 0.5 0.5" specular="0.1 0.1 0.1"/>
    <map znear="0.01" zfar="200"/>
    <quality shadowsize="1024"/>
  </visual>

  <default>
    <default class="obstacle">
      <geom type="box" density="0" mass="0" rgba="0.8 0.55 0.2 0.8" group="1"/>
    </default>
  </default>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.25 0.28 0.32" rgb2="0.18 0.2 0.24"
             width="512" height="512" mark="edge" markrgb="0.5 0.5 0.5"/>
    <material name="floor" texture="grid" texrepeat="8 8" reflectance="0"/>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.7 0.9" rgb2="0.1 0.12 0.18"
             width="512" height="512"/>
  </asset>

  <worldbody>
    <!-- Floor z = 0. Plane half-size 6 m covers the arena x, y in [-4, 4]. -->
    <geom name="floor" type="plane" size="6 6 0.1" material="floor" group="1"/>
    <light name="sun" directional="true" pos="0 0 20" dir="0.3 0.2 -1" diffuse="0.7 0.7 0.7"
           specular="0.2 0.2 0.2" castshadow="true"/>
    <light name="fill" directional="true" pos="0 0 20" dir="-0.4 -0.3 -1" diffuse="0.25 0.25 0.25"
           specular="0 0 0" castshadow="false"/>

    <!-- The paper's box obstacle, static: centre (L + U) / 2, half size (U - L) / 2. -->
    <geom name="obstacle" class="obstacle" pos="1.65 1.95 2.15" size="0.25 0.55 0.75"/>

    <!-- Fixed wide view of the whole arena (x, y in [-4, 4], z in [0, 12]), aimed at
         (0, 0, 5). Camera looks along its -z axis; xyaxes give its x and y axes. -->
    <camera name="wide" mode="fixed" pos="11 -11 9"
            xyaxes="0.70710678 0.70710678 0 -0.17609018 0.17609018 0.96849597" fovy="50"/>
    <!-- Follows the formation: a world-body camera in mode "trackcom" keeps a fixed offset from
         the centre of mass of the world subtree, i.e. of all vehicles (obstacles are massless).
         pos is that offset: build_world adds the initial formation CoM; it looks at the CoM. -->
    <camera name="follow" mode="trackcom" pos="3.5 -3.5 3.5"
            xyaxes="0.70710678 0.70710678 0 -0.40825 0.40825 0.81650" fovy="60"/>
  </worldbody>
</mujoco>
