<!--
  One-link arm driven by a brush DC motor: example 2 of Yang & Pei (2020), eqs. (50)-(51),
  with the physically consistent constants of Dawson, Carroll & Schneider (1994) ("dawson1994").

  theta = 0 hangs straight down; the hinge axis is -y, so a positive theta swings the payload
  towards +x. The compiled joint inertia, gravity moment and damping equal D K_tau, N K_tau and
  B K_tau of the dawson1994 set:
    D K_tau = J + m L0^2/3 + M0 L0^2 + 2 M0 R0^2/5 = 0.073096 kg m^2
    N K_tau = (m L0/2 + M0 L0) G                  = 2.791726 N m
    B K_tau = B0                                  = 0.01625 N m s/rad
  The armature current I is stepped exactly in the compiled loop beside mj_step
  (fadi_mj/domains/arm/mujoco_loop.py); the motor torque K_tau I enters through the actuator
  "motor" (ctrl = I [A], gear = K_tau [N m/A]). Variants (the paper's printed constants, other
  payloads) are built from this file by fadi_mj.domains.arm.mujoco_plant.build_spec, which
  applies an ArmParameters to it at load.
  Units: SI, radians.
-->
<mujoco model="one_link_arm">
  <compiler angle="radian" autolimits="true"/>

  <!-- G = 9.8 m/s^2; the plant sets timestep and integrator from the scenario (plant.dt,
       plant.integrator), whatever this file's option says. -->
  <option timestep="1e-4" integrator="RK4" gravity="0 0 -9.8">
    <flag contact="disable" energy="enable"/>
  </option>

  <default>
    <default class="arm">
      <!-- armature: rotor inertia J = 1.625e-3 kg m^2; damping: B0 = 16.25e-3 N m s/rad -->
      <joint type="hinge" axis="0 -1 0" armature="1.625e-3" damping="0.01625"/>
      <geom contype="0" conaffinity="0" group="1"/>
    </default>
  </default>

  <!-- What the recording's scene and the video (output.video) draw; none of it enters the
       dynamics: the floor collides with nothing (contype = conaffinity = 0, and contacts are off). -->
  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.96 0.97 0.99" rgb2="0.78 0.82 0.9"
             width="64" height="64"/>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.84 0.84 0.87" rgb2="0.74 0.74 0.78"
             width="256" height="256"/>
    <material name="floor" texture="grid" texrepeat="8 8"/>
  </asset>

  <worldbody>
    <light name="key" pos="0.3 -1.0 0.8" dir="-0.3 1 -0.8"/>
    <!-- 0.45 m below the pivot: below the payload's lowest point (L0 + R0 = 0.328 m) -->
    <geom name="floor" type="plane" size="1 1 0.05" pos="0 0 -0.45" material="floor"
          contype="0" conaffinity="0"/>
    <!-- face-on to the swing plane (x-z; the hinge axis is y) from 1.15 m, 0.3 m up, aimed at
         (0, 0, -0.05): xyaxes = (camera right, camera up) -->
    <camera name="side" mode="fixed" pos="0 -1.1 0.3" xyaxes="1 0 0 0 0.303 0.953"/>
    <!-- The mount turns about the joint axis at rate d_1 (the mismatched disturbance). As a mocap
         body it is kinematic: posed each step, invisible to the dynamics (the paper's structure). -->
    <body name="mount" mocap="true">
      <inertial pos="0 0 0" mass="1" diaginertia="1e-3 1e-3 1e-3"/>
      <geom name="mount_disc" class="arm" type="cylinder" size="0.04 0.01" euler="1.5707963 0 0"
            rgba="0.3 0.3 0.35 1"/>
      <body name="link" childclass="arm">
        <!-- link: uniform rod, m = 1 kg, L0 = 0.305 m, centre at L0/2; m L0^2/12 = 7.752e-3 kg m^2
             about the centre (the rod's own axis gets a negligible 1e-7) -->
        <inertial pos="0 0 -0.1525" mass="1" diaginertia="7.752083e-3 7.752083e-3 1e-7"/>
        <joint name="hinge"/>
        <geom name="link_rod" type="capsule" fromto="0 0 0 0 0 -0.305" size="0.008"
              rgba="0.75 0.75 0.8 1"/>
        <!-- payload sphere: M0 = 0.434 kg, R0 = 0.023 m, centred at L0; 2 M0 R0^2/5 = 9.18344e-5 -->
        <body name="payload" pos="0 0 -0.305">
          <inertial pos="0 0 0" mass="0.434" diaginertia="9.18344e-5 9.18344e-5 9.18344e-5"/>
          <geom name="payload_sphere" type="sphere" size="0.023" rgba="0.85 0.35 0.2 1"/>
          <site name="payload_centre" pos="0 0 0" size="0.005"/>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <!-- motor torque K_tau I: ctrl is the armature current I [A], gear K_tau = 0.9 N m/A -->
    <motor name="motor" joint="hinge" gear="0.9"/>
  </actuator>

  <sensor>
    <jointpos name="hinge_angle" joint="hinge"/>
    <jointvel name="hinge_velocity" joint="hinge"/>
  </sensor>

  <keyframe>
    <!-- the paper's x(0): theta = 0, dtheta/dt = 2 rad/s (the current I(0) = 1 A lives in Python) -->
    <key name="home" qpos="0" qvel="2" mpos="0 0 0" mquat="1 0 0 0"/>
  </keyframe>
</mujoco>
