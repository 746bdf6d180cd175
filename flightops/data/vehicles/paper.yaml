# flightops vehicle profile: paper. SI units (angles in degrees).
# Written by tools/write_vehicle_profiles.py from flightops/vehicle/profiles.py, where each figure's
# derivation and source is given. Copy this file to describe your own vehicle:
#   flightops control my_vehicle.yaml;  vehicle: {profile: my_vehicle.yaml} in a mission spec;
#   flightops fly ... --vehicle my_vehicle.yaml
format: flightops-vehicle/1
name: paper
description: The paper's simulated quadrotor (Table I), PX4-like onboard loop
mass: 0.75
inertia:
- [0.004, 0.001, 0.0]
- [0.001, 0.004, 0.0]
- [0.0, 0.0, 0.008]
drag_translational: [0.01, 0.01, 0.01]
drag_rotational: [0.01, 0.01, 0.01]
rotors:
  arm_length: 0.17
  thrust_coefficient: 3.800361570247934e-06
  torque_ratio: 0.016
  speed_min: 100.0
  speed_max: 1100.0
  time_constant_up: 0.03
  time_constant_down: 0.03
  rotor_inertia: 0.0
inner:
  kind: px4
  attitude_p: [6.5, 6.5, 2.8]
  attitude_i: [0.0, 0.0, 0.0]
  attitude_i_limit: [0.0, 0.0, 0.0]
  rate_p: [0.03641998579881655, 0.03641998579881655, 0.05260664615384614]
  rate_i: [0.04855998106508874, 0.04855998106508874, 0.02630332307692307]
  rate_d: [0.0007283997159763311, 0.0007283997159763311, 0.0]
  rate_i_limit: [0.2122355769230769, 0.2122355769230769, 0.2122355769230769]
  rate_max: [3.839724354387525, 3.839724354387525, 3.490658503988659]
thrust_map:
  kind: px4_normalised
  pwm_a: 0.0
  pwm_b: 0.0
  hover_command: 0.4
  hover_newtons: 7.3575
  motor_factor: 0.0
  command_max: 1.0
battery:
  cells: 3
  capacity_ah: 2.2
  internal_resistance: 0.05
  idle_current: 0.3
  current_per_newton: 1.2
  cell_ocv: [3.27, 3.61, 3.69, 3.71, 3.73, 3.77, 3.79, 3.82, 3.87, 3.97, 4.15]
sensor:
  position_sigma: 0.02
  velocity_sigma: 0.05
  latency: 0.0
  source_latency: 0.0
crash_speed: 2.0
tip_angle_deg: 60.0
tumble_angle_deg: 80.0
tumble_time: 0.5
body_radius: 0.29700000000000004
sources:
  mass, inertia, drag: the paper, Table I
  rotors, battery, sensor: ASSUMED (see comments)
  sensor latency: 'the paper: none in its simulation (Section V)'
