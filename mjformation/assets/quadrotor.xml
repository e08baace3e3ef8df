<!--
  One quadrotor of the paper (Table 1), plus ("+") configuration, body frame x forward, z up.
  Units: m, kg, s, N. Sources and choices: README.md in this directory.
-->
<mujoco model="quadrotor">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="quadrotor">
      <default class="visual">
        <geom group="2" contype="0" conaffinity="0" density="0" mass="0"/>
      </default>
      <default class="collision">
        <geom group="3" density="0" mass="0" condim="3" friction="1 0.005 0.0001" rgba="0.9 0.3 0.3 0.25"/>
        <default class="propeller_collision">
          <geom type="cylinder" size="0.1 0.012"/>
        </default>
      </default>
      <default class="rotor">
        <site type="cylinder" size="0.01 0.005" group="4" rgba="1 1 0 1"/>
      </default>
      <default class="motor">
        <motor ctrlrange="0 8"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="frame" rgba="0.15 0.15 0.17 1"/>
    <material name="arm" rgba="0.35 0.35 0.38 1"/>
    <material name="prop_ccw" rgba="0.2 0.45 0.85 0.6"/>
    <material name="prop_cw" rgba="0.85 0.45 0.2 0.6"/>
    <material name="marker" rgba="0.9 0.1 0.1 1"/>
  </asset>

  <worldbody>
    <body name="quadrotor" childclass="quadrotor">
      <freejoint name="root"/>
      <!-- Table 1: m = 1 kg, Ix = Iy = 1.71e-2, Iz = 2.86e-2 kg m^2, principal axes = body axes. -->
      <inertial pos="0 0 0" mass="1" diaginertia="0.0171 0.0171 0.0286"/>

      <geom name="hub_visual" class="visual" type="box" size="0.05 0.05 0.025" material="frame"/>
      <geom name="arm_x_visual" class="visual" type="box" size="0.2 0.012 0.008" material="arm"/>
      <geom name="arm_y_visual" class="visual" type="box" size="0.012 0.2 0.008" material="arm"/>
      <geom name="nose_visual" class="visual" type="sphere" size="0.012" pos="0.04 0 0.015" material="marker"/>
      <geom name="prop0_visual" class="visual" type="cylinder" size="0.1 0.003" pos="0.2 0 0.03" material="prop_ccw"/>
      <geom name="prop1_visual" class="visual" type="cylinder" size="0.1 0.003" pos="0 0.2 0.03" material="prop_cw"/>
      <geom name="prop2_visual" class="visual" type="cylinder" size="0.1 0.003" pos="-0.2 0 0.03" material="prop_ccw"/>
      <geom name="prop3_visual" class="visual" type="cylinder" size="0.1 0.003" pos="0 -0.2 0.03" material="prop_cw"/>
      <geom name="leg0_visual" class="visual" type="capsule" size="0.006" fromto="0.06 0.06 -0.02 0.09 0.09 -0.1" material="frame"/>
      <geom name="leg1_visual" class="visual" type="capsule" size="0.006" fromto="-0.06 0.06 -0.02 -0.09 0.09 -0.1" material="frame"/>
      <geom name="leg2_visual" class="visual" type="capsule" size="0.006" fromto="-0.06 -0.06 -0.02 -0.09 -0.09 -0.1" material="frame"/>
      <geom name="leg3_visual" class="visual" type="capsule" size="0.006" fromto="0.06 -0.06 -0.02 0.09 -0.09 -0.1" material="frame"/>

      <geom name="hub_collision" class="collision" type="box" size="0.055 0.055 0.03"/>
      <geom name="arm_x_collision" class="collision" type="box" size="0.2 0.015 0.012"/>
      <geom name="arm_y_collision" class="collision" type="box" size="0.015 0.2 0.012"/>
      <geom name="prop0_collision" class="propeller_collision" pos="0.2 0 0.03"/>
      <geom name="prop1_collision" class="propeller_collision" pos="0 0.2 0.03"/>
      <geom name="prop2_collision" class="propeller_collision" pos="-0.2 0 0.03"/>
      <geom name="prop3_collision" class="propeller_collision" pos="0 -0.2 0.03"/>
      <geom name="leg0_collision" class="collision" type="capsule" size="0.008" fromto="0.06 0.06 -0.02 0.09 0.09 -0.1"/>
      <geom name="leg1_collision" class="collision" type="capsule" size="0.008" fromto="-0.06 0.06 -0.02 -0.09 0.09 -0.1"/>
      <geom name="leg2_collision" class="collision" type="capsule" size="0.008" fromto="-0.06 -0.06 -0.02 -0.09 -0.09 -0.1"/>
      <geom name="leg3_collision" class="collision" type="capsule" size="0.008" fromto="0.06 -0.06 -0.02 0.09 -0.09 -0.1"/>

      <!-- Rotor sites: thrust acts along each site's +z; rotor j at arm tip, in the rotor plane. -->
      <site name="rotor0" class="rotor" pos="0.2 0 0.03"/>
      <site name="rotor1" class="rotor" pos="0 0.2 0.03"/>
      <site name="rotor2" class="rotor" pos="-0.2 0 0.03"/>
      <site name="rotor3" class="rotor" pos="0 -0.2 0.03"/>
      <site name="imu" pos="0 0 0" size="0.01" group="4" rgba="0 1 0 1"/>
    </body>
  </worldbody>

  <!--
    Thrust T_j (N) = ctrl_j. Rotor reaction (yaw) moment = +-k T_j about the rotor axis with
    k = d / b = 7.5e-7 / 3.13e-5 = 0.023961661341853 m (Bouabdallah OS4, see README.md).
    Rotors 0 and 2 (+x, -x) spin clockwise seen from above: reaction moment +z.
    Rotors 1 and 3 (+y, -y) spin counter-clockwise: reaction moment -z.
  -->
  <actuator>
    <motor name="thrust0" class="motor" site="rotor0" gear="0 0 1 0 0 0.023961661341853"/>
    <motor name="thrust1" class="motor" site="rotor1" gear="0 0 1 0 0 -0.023961661341853"/>
    <motor name="thrust2" class="motor" site="rotor2" gear="0 0 1 0 0 0.023961661341853"/>
    <motor name="thrust3" class="motor" site="rotor3" gear="0 0 1 0 0 -0.023961661341853"/>
  </actuator>

  <sensor>
    <gyro name="gyro" site="imu"/>
    <accelerometer name="accelerometer" site="imu"/>
    <framequat name="orientation" objtype="site" objname="imu"/>
  </sensor>

  <keyframe>
    <key name="hover" qpos="0 0 1 1 0 0 0" qvel="0 0 0 0 0 0" ctrl="2.4525 2.4525 2.4525 2.4525"/>
  </keyframe>
</mujoco>
