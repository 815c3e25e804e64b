<!--
  Two-link arm in a vertical plane, each joint driven by its own geared brush DC motor
  (issue 14; fadi_mj.domains.two_link, TwoLinkParameters holds the same constants).

  Mechanics: the two-link planar elbow manipulator of Spong, Hutchinson & Vidyasagar, "Robot
  Modeling and Control" (Wiley 2006), section 7.4: uniform-rod links, a payload sphere centred at
  the tip of link 2. Dimensions of a small tabletop arm of aluminium bar, chosen to fit the
  motors (not the data of a published arm). Both hinges turn about -y (as the one-link arm):
  q = 0 hangs straight down, a positive angle swings the tip towards +x; gravity along -z.

  Motors: maxon RE 25, diameter 25 mm, graphite brushes, 20 W, 24 V winding, order number 118752
  (maxon motor catalogue; values as transcribed in APBTeam's public motor models): torque
  constant k_t = 23.4 mNm/A, speed constant 407 rpm/V (k_b = 23.46 mV s/rad), terminal
  resistance 2.32 Ohm, inductance 0.24 mH, rotor inertia J_m = 10.3 g cm^2. Gearheads: maxon
  GP 32 C planetary, nominal 111:1 at the shoulder and 51:1 at the elbow, taken as ideal
  (efficiency and gearhead inertia left out). The supply limits the terminal voltage to 12 V.

  The armature currents are integrated in Python (fadi_mj/domains/two_link/mujoco_plant.py):
  each actuator's ctrl is its motor current [A] and its gear the joint torque per ampere N k_t
  [N m/A], as the one-link arm's "motor". The rotors enter as joint armature J_m N^2 (their own
  gyroscopic coupling, of order J_m N, is left out).

  Lumped (fadi_mj.domains.two_link.model.TwoLinkParameters.inertia_constants):
    a1 = I1 + m1 lc1^2 + (m2 + mp) l1^2    = 0.035416667 kg m^2
    a2 = I2 + m2 lc2^2 + Ip + mp l2^2      = 0.008016    kg m^2
    a3 = l1 (m2 lc2 + mp l2)               = 0.0125      kg m^2
    G1 = g (m1 lc1 + (m2 + mp) l1)         = 1.594125    N m
    G2 = g (m2 lc2 + mp l2)                = 0.4905      N m
  Units: SI, radians.
-->
<mujoco model="two_link_arm">
  <compiler angle="radian" autolimits="true"/>

  <!-- g = 9.81 m/s^2; classical RK4 at 0.1 ms (the electrical time constant L/R is 0.10 ms and
       is integrated exactly in Python; the mechanics are much slower). -->
  <option timestep="1e-4" integrator="RK4" gravity="0 0 -9.81">
    <flag contact="disable" energy="enable"/>
  </option>

  <default>
    <default class="arm">
      <!-- damping: B = 0.01 N m s/rad, an assumed viscous friction of gearhead and bearings -->
      <joint type="hinge" axis="0 -1 0" damping="0.01"/>
      <geom contype="0" conaffinity="0" group="1"/>
    </default>
  </default>

  <!-- What the recording's scene and the video (output.video) draw; none of it enters the
       dynamics: the floor collides with nothing (contype = conaffinity = 0). -->
  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.96 0.97 0.99" rgb2="0.78 0.82 0.9"
             width="64" height="64"/>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.84 0.84 0.87" rgb2="0.74 0.74 0.78"
             width="256" height="256"/>
    <material name="floor" texture="grid" texrepeat="8 8"/>
  </asset>

  <worldbody>
    <light name="key" pos="0.3 -1.0 0.8" dir="-0.3 1 -0.8"/>
    <!-- 0.6 m below the shoulder: below the reach l1 + l2 + payload radius = 0.47 m -->
    <geom name="floor" type="plane" size="1.2 1.2 0.05" pos="0 0 -0.6" material="floor"
          contype="0" conaffinity="0"/>
    <!-- face-on to the swing plane (x-z) from 1.65 m, 0.3 m up, aimed at (0, 0, -0.1) -->
    <camera name="side" mode="fixed" pos="0 -1.6 0.3" xyaxes="1 0 0 0 0.2425 0.970"/>
    <!-- the base is welded to the world (no joint): its mass does not enter the dynamics -->
    <body name="base">
      <inertial pos="0 0 0" mass="1" diaginertia="1e-3 1e-3 1e-3"/>
      <geom name="base_disc" class="arm" type="cylinder" size="0.04 0.01" euler="1.5707963 0 0"
            rgba="0.3 0.3 0.35 1"/>
      <body name="link1" childclass="arm">
        <!-- link 1: uniform rod, m1 = 0.5 kg, l1 = 0.25 m, centre at lc1 = 0.125 m;
             I1 = m1 l1^2/12 = 2.6041667e-3 kg m^2 (the rod's own axis gets a negligible 1e-7) -->
        <inertial pos="0 0 -0.125" mass="0.5"
                  diaginertia="0.0026041666666666665 0.0026041666666666665 1e-7"/>
        <!-- shoulder: armature J_m N1^2 = 10.3e-7 * 111^2 = 0.01269063 kg m^2 -->
        <joint name="shoulder" armature="0.01269063"/>
        <geom name="link1_rod" type="capsule" fromto="0 0 0 0 0 -0.25" size="0.01"
              rgba="0.75 0.75 0.8 1"/>
        <body name="link2" pos="0 0 -0.25">
          <!-- link 2: uniform rod, m2 = 0.3 kg, l2 = 0.20 m, centre at lc2 = 0.10 m;
               I2 = m2 l2^2/12 = 1.0e-3 kg m^2 -->
          <inertial pos="0 0 -0.1" mass="0.3" diaginertia="0.001 0.001 1e-7"/>
          <!-- elbow: armature J_m N2^2 = 10.3e-7 * 51^2 = 0.00267903 kg m^2 -->
          <joint name="elbow" armature="0.00267903"/>
          <geom name="link2_rod" type="capsule" fromto="0 0 0 0 0 -0.2" size="0.008"
                rgba="0.75 0.75 0.8 1"/>
          <!-- payload sphere: mp = 0.1 kg, rp = 0.02 m, centred at l2; 2 mp rp^2/5 = 1.6e-5 -->
          <body name="payload" pos="0 0 -0.2">
            <inertial pos="0 0 0" mass="0.1" diaginertia="1.6e-5 1.6e-5 1.6e-5"/>
            <geom name="payload_sphere" type="sphere" size="0.02" rgba="0.85 0.35 0.2 1"/>
            <site name="payload_centre" pos="0 0 0" size="0.005"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <!-- joint torques N k_t i: ctrl is the motor current i [A]; gear N1 k_t = 111 * 0.0234 and
         N2 k_t = 51 * 0.0234 N m/A -->
    <motor name="motor1" joint="shoulder" gear="2.5974"/>
    <motor name="motor2" joint="elbow" gear="1.1934"/>
  </actuator>

  <sensor>
    <jointpos name="shoulder_angle" joint="shoulder"/>
    <jointvel name="shoulder_velocity" joint="shoulder"/>
    <jointpos name="elbow_angle" joint="elbow"/>
    <jointvel name="elbow_velocity" joint="elbow"/>
  </sensor>

  <keyframe>
    <!-- hanging at rest (the motor currents, 0 A, live in Python) -->
    <key name="home" qpos="0 0" qvel="0 0"/>
  </keyframe>
</mujoco>
