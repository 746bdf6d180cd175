# flightops vehicle profile: crazyflie21. SI units (angles in degrees).
# Written by tools/write_vehicle_profiles.py from flightops/vehicle/profiles.py, where each figure's
# derivation and source is given. Copy this file to describe your own vehicle:
#   flightops control my_vehicle.yaml;  vehicle: {profile: my_vehicle.yaml} in a mission spec;
#   flightops fly ... --vehicle my_vehicle.yaml
format: flightops-vehicle/1
name: crazyflie21
description: Bitcraze Crazyflie 2.1 (brushed, legacy propellers), Förster 2015 / Bitcraze figures
mass: 0.029
inertia:
- [1.66e-05, 8.3e-07, 7.2e-07]
- [8.3e-07, 1.66e-05, 1.8e-06]
- [7.2e-07, 1.8e-06, 2.93e-05]
drag_translational: [0.003, 0.003, 0.003]
drag_rotational: [1.0e-07, 1.0e-07, 1.0e-07]
rotors:
  arm_length: 0.046
  thrust_coefficient: 2.447081819949567e-08
  torque_ratio: 0.005964552
  speed_min: 0.0
  speed_max: 2550.3588628644575
  time_constant_up: 0.072
  time_constant_down: 0.072
  rotor_inertia: 2.5e-08
inner:
  kind: crazyflie
  attitude_p: [6.0, 6.0, 6.0]
  attitude_i: [3.0, 3.0, 1.0]
  attitude_i_limit: [0.3490658503988659, 0.3490658503988659, 6.283185307179586]
  rate_p: [0.0024876138949483763, 0.0024876138949483763, 0.00043791437575433793]
  rate_i: [0.004975227789896753, 0.004975227789896753, 6.094308395914536e-05]
  rate_d: [2.4876138949483765e-05, 2.4876138949483765e-05, 0.0]
  rate_i_limit: [0.0028915757288149532, 0.0028915757288149532, 0.00017731170048345153]
  rate_max: [12.566370614359172, 12.566370614359172, 6.981317007977318]
thrust_map:
  kind: crazyflie_pwm
  pwm_a: 0.091492681
  pwm_b: 0.067673604
  hover_command: 0.0
  hover_newtons: 0.0
  motor_factor: 0.0
  command_max: 65535.0
battery:
  cells: 1
  capacity_ah: 0.25
  internal_resistance: 0.17
  idle_current: 0.24
  current_per_newton: 7.3943792154563655
  cell_ocv: [3.27, 3.61, 3.69, 3.71, 3.73, 3.77, 3.79, 3.82, 3.87, 3.97, 4.15]
sensor:
  position_sigma: 0.001
  velocity_sigma: 0.01
  latency: 0.016
  source_latency: 0.0
crash_speed: 1.5
tip_angle_deg: 60.0
tumble_angle_deg: 80.0
tumble_time: 0.5
body_radius: 0.069
sources:
  pwm_to_thrust, torque_ratio, arm_length, inertia: bitcraze/crazyflie-firmware physical constants ('based on Julian
    Förster's System Identification of a Crazyflie', ETH 2015)
  mass, inner-loop gains: bitcraze/crazyflie-firmware src/platform/interface/platform_defaults_cf2.h
  thrust_coefficient, battery current: Bitcraze docs, 'PWM to Thrust' (thrust-stand table, rpm fit)
  motor time constant: RotorPy crazyflie_params tau_m (Eschmann et al. 2024)
  sensor latency: measured on the firmware's SITL build (docs/real-firmware.md, Kalman filter)
