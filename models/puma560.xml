<!--
  Unimation PUMA 560, all six joints (issue 32: the serial arm's flagship; the serial_arm
  domain drives it with a DC motor per joint from models/puma560_motors.toml; docs/ARMS.md).

  Source of every number: P. Corke and B. Armstrong-Helouvry, "A search for consensus among
  model parameters reported for the PUMA 560 robot", Proc. IEEE ICRA 1994, pp. 1608-1613, as
  the Robotics Toolbox for MATLAB transcribes it (mdl_puma560.m, "params of 8/95"; standard
  Denavit-Hartenberg convention, SI units):

    joint   d [m]     a [m]    alpha [rad]   m [kg]  r (COG in link frame i) [m]
    1       0         0         pi/2         0       (0, 0, 0)
    2       0         0.4318    0            17.4    (-0.3638, 0.006, 0.2275)
    3       0.15005   0.0203   -pi/2         4.8     (-0.0203, -0.0141, 0.070)
    4       0.4318    0         pi/2         0.82    (0, 0.019, 0)
    5       0         0        -pi/2         0.34    (0, 0, 0)
    6       0         0         0            0.09    (0, 0, 0.032)

    inertia about the COG in link frame i, (Ixx, Iyy, Izz) [kg m^2], products 0:
    1 (0, 0.35, 0)  2 (0.13, 0.524, 0.539)  3 (0.066, 0.086, 0.0125)
    4 (1.8e-3, 1.3e-3, 1.8e-3)  5 (0.3e-3, 0.4e-3, 0.3e-3)  6 (0.15e-3, 0.15e-3, 0.04e-3)

    motor inertia J_m [kg m^2]: 200e-6 (joints 1-3), 33e-6 (4-6)
    gear ratio G: -62.6111, 107.815, -53.7063, 76.0364, 71.923, 76.686
    (viscous friction B at the motor [N m s/rad]: 1.48e-3, 0.817e-3, 1.38e-3, 71.2e-6,
    82.6e-6, 36.7e-6; Coulomb friction Tc at the motor, (+, -) [N m]: (0.395, -0.435),
    (0.126, -0.071), (0.132, -0.105), (11.2e-3, -16.9e-3), (9.26e-3, -14.5e-3),
    (3.96e-3, -10.5e-3): for the motor table, not in this file)

  How the numbers become MJCF: body i is DH frame i-1 turned by q_i about its z (the hinge
  "j<i>" about 0 0 1 at its origin); body i+1 sits at (a_i, 0, d_i) in body i, turned by
  alpha_i about x (quat (cos alpha_i/2, sin alpha_i/2, 0, 0)); link i's inertial frame is
  DH frame i: at (a_i, 0, d_i) + Rx(alpha_i) r_i in body i, oriented by Rx(alpha_i), with the
  table's diagonal inertia. tests/test_rigid.py checks the bodies', COGs' and inertias' world
  poses against the DH product at random joint angles.

  Choices where the consensus set gives nothing usable here:
  - link 1's mass is 0 (the paper found no value; it does not enter: its COG is on joint 1's
    fixed axis), and its inertia (0, 0.35, 0) is no inertia tensor (MuJoCo refuses Ixx + Izz
    < Iyy); only Iyy (about joint 1's axis, the only axis link 1 turns about) enters the
    dynamics, so Ixx = Izz = 0.175 (half of Iyy, the least that makes a tensor) are chosen,
    with a mass of 1e-6 kg where MuJoCo needs one > 0.
  - link 3's inertia (0.066, 0.086, 0.0125) is no inertia tensor either: Iyy exceeds
    Ixx + Izz = 0.0785, which no rigid body can have. Iyy = 0.0785 is used (the largest a body
    with those Ixx, Izz can have: 8.7 % below the table's; the smallest change of one value
    that makes a tensor). MuJoCo's balanceinertia would set all three to their mean instead.
  - the armature of joint i is J_m G_i^2 (the rotor reflected through its gear, as the
    issue asks), to 12 digits.
  - joint limits (the toolbox's qlim) are left out: the twin and MuJoCo are compared without
    them; gravity along -z, 9.81 m/s^2; no contacts; the geoms are for the scene only (their
    mass is not used: every body has an explicit inertial).
-->
<mujoco model="puma560">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="1e-4" integrator="RK4" gravity="0 0 -9.81">
    <flag contact="disable"/>
  </option>

  <default>
    <joint type="hinge" axis="0 0 1"/>
    <geom contype="0" conaffinity="0" rgba="0.75 0.75 0.78 1"/>
  </default>

  <worldbody>
    <geom name="pedestal" type="cylinder" size="0.08 0.3" pos="0 0 -0.3"
          rgba="0.35 0.35 0.4 1"/>
    <body name="link1" pos="0 0 0">
      <joint name="j1" armature="0.784029968642"/>
      <inertial pos="0 0 0" quat="0.70710678118654757 0.70710678118654746 0 0"
                mass="1e-6" diaginertia="0.175 0.35 0.175"/>
      <geom name="link1_geom" type="cylinder" size="0.07 0.08"/>
      <body name="link2" pos="0 0 0" quat="0.70710678118654757 0.70710678118654746 0 0">
        <joint name="j2" armature="2.324814845"/>
        <inertial pos="0.068 0.006 0.2275" quat="1 0 0 0" mass="17.4"
                  diaginertia="0.13 0.524 0.539"/>
        <geom name="link2_geom" type="capsule" size="0.06" fromto="0 0 0.2 0.4318 0 0.2"/>
        <body name="link3" pos="0.4318 0 0">
          <joint name="j3" armature="0.576873331938"/>
          <inertial pos="0 0.07 0.16415" quat="0.70710678118654757 -0.70710678118654746 0 0"
                    mass="4.8" diaginertia="0.066 0.0785 0.0125"/>
          <geom name="link3_geom" type="capsule" size="0.045"
                fromto="0.0203 0 0.15005 0.0203 -0.4318 0.15005"/>
          <body name="link4" pos="0.0203 0 0.15005"
                quat="0.70710678118654757 -0.70710678118654746 0 0">
            <joint name="j4" armature="0.19079062612368"/>
            <inertial pos="0 0 0.4508" quat="0.70710678118654757 0.70710678118654746 0 0"
                      mass="0.82" diaginertia="1.8e-3 1.3e-3 1.8e-3"/>
            <geom name="link4_geom" type="capsule" size="0.03" fromto="0 0 0.33 0 0 0.4318"/>
            <body name="link5" pos="0 0 0.4318"
                  quat="0.70710678118654757 0.70710678118654746 0 0">
              <joint name="j5" armature="0.170706291657"/>
              <inertial pos="0 0 0" quat="0.70710678118654757 -0.70710678118654746 0 0"
                        mass="0.34" diaginertia="0.3e-3 0.4e-3 0.3e-3"/>
              <geom name="link5_geom" type="sphere" size="0.035"/>
              <body name="link6" pos="0 0 0"
                    quat="0.70710678118654757 -0.70710678118654746 0 0">
                <joint name="j6" armature="0.194064505668"/>
                <inertial pos="0 0 0.032" quat="1 0 0 0" mass="0.09"
                          diaginertia="0.15e-3 0.15e-3 0.04e-3"/>
                <geom name="flange" type="cylinder" size="0.02 0.01" pos="0 0 0.05"/>
                <site name="tool" pos="0 0 0"/>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
