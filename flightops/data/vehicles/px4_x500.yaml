# flightops vehicle profile: px4_x500. SI units (angles in degrees).
# Written by tools/write_vehicle_profiles.py from flightops/vehicle/profiles.py, where each figure's
# derivation and source is given. Copy this file to describe your own vehicle:
#   flightops control my_vehicle.yaml;  vehicle: {profile: my_vehicle.yaml} in a mission spec;
#   flightops fly ... --vehicle my_vehicle.yaml
format: flightops-vehicle/1
name: px4_x500
description: Holybro X500 as PX4's Gazebo model x500 (gz-sim MulticopterMotorModel figures)
mass: 2.0643076923076924
inertia:
- [0.02166666666666667, 0.0, 0.0]
- [0.0, 0.02166666666666667, 0.0]
- [0.0, 0.0, 0.04000000000000001]
drag_translational: [0.1, 0.1, 0.1]
drag_rotational: [0.001, 0.001, 0.001]
rotors:
  arm_length: 0.24607315985291853
  thrust_coefficient: 8.54858e-06
  torque_ratio: 0.016
  speed_min: 150.0
  speed_max: 1000.0
  time_constant_up: 0.0125
  time_constant_down: 0.025
  rotor_inertia: 0.0
inner:
  kind: px4
  attitude_p: [4.0, 4.0, 2.8]
  attitude_i: [0.0, 0.0, 0.0]
  attitude_i_limit: [0.0, 0.0, 0.0]
  rate_p: [0.6310728278566385, 0.6310728278566385, 0.109421824]
  rate_i: [0.8414304371421848, 0.8414304371421848, 0.054710912]
  rate_d: [0.012621456557132772, 0.012621456557132772, 0.0]
  rate_i_limit: [1.262145655713277, 1.262145655713277, 0.164132736]
  rate_max: [3.839724354387525, 3.839724354387525, 3.490658503988659]
thrust_map:
  kind: px4_normalised
  pwm_a: 0.0
  pwm_b: 0.0
  hover_command: 0.6
  hover_newtons: 20.250858461538463
  motor_factor: 0.0
  command_max: 1.0
battery:
  cells: 4
  capacity_ah: 5.0
  internal_resistance: 0.06
  idle_current: 0.5
  current_per_newton: 0.6
  cell_ocv: [3.27, 3.61, 3.69, 3.71, 3.73, 3.77, 3.79, 3.82, 3.87, 3.97, 4.15]
sensor:
  position_sigma: 0.02
  velocity_sigma: 0.05
  latency: 0.012
  source_latency: 0.0
crash_speed: 2.5
tip_angle_deg: 60.0
tumble_angle_deg: 80.0
tumble_time: 0.5
body_radius: 0.41107315985291853
sources:
  mass, inertia, rotor geometry: PX4/PX4-gazebo-models models/x500_base/model.sdf
  motor constants: PX4/PX4-gazebo-models models/x500/model.sdf (MulticopterMotorModel)
  idle speed, hover thrust: PX4-Autopilot ROMFS airframe 4001_gz_x500
  inner-loop gains: PX4 parameter reference defaults (MC_*_P, MC_*RATE_*)
  sensor latency: the links' 50 Hz position stream on PX4 SITL (docs/real-firmware.md)
