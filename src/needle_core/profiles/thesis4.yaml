# The model of Ch 3: a carrier plus three revolute links, every link L = 0.05 m
# (Eq 3.10), a 5 cm stroke (Eq 3.8), each joint with its own actuator.
name: thesis4
description: "Ch 3 model: carrier + 3 revolute links of 0.05 m, independent joints"
geometry:
  carrier_length_m: 0.05
  link_lengths_m: [0.05, 0.05, 0.05]
  section_width_m: 0.015
  section_thickness_m: 0.007
material:
  density_kg_per_m3: 2700.0
  youngs_modulus_pa: 7.0e+10
carrier_extra_mass_kg: 0.0
limits:
  # Eq 3.8 peaks at 0.015 m/s and 0.012 m/s^2 on the stage; joint ranges assumed.
  position_min: [0.0, -0.5, -0.5, -0.5]
  position_max: [0.05, 0.5, 0.5, 0.5]
  velocity_max: [0.02, 0.5, 0.5, 0.5]
  acceleration_max: [0.05, 2.0, 2.0, 2.0]
stage:
  motor: "Oriental Motor PK265"
  driver: "CMD2120P"
  full_step_deg: 1.8
  travel_per_full_step_m: 1.0e-5
  microsteps: 1
  max_step_rate_hz: 2000.0
  max_accel_steps_per_s2: 5000.0
  holding_torque_nm: 0.53
  lead_m: 0.002
  screw_efficiency: 0.3
  thrust_model: torque
  thesis_thrust_n: 0.53
  timing:
    min_pulse_width_s: 2.0e-5
    min_step_spacing_s: 2.0e-5
    dir_setup_s: 2.0e-5
    dir_hold_s: 2.0e-5
    source: "LinuxCNC stepper timing, unknown-drive rule (20 us); no CMD2120P figure found"
swim:
  motor: "STEP-SYN 103-540-26"
  driver: "L297 + L298N"
  full_step_deg: 1.8
  command_unit_deg: 2.1
  microsteps: 1
  max_step_rate_hz: 400.0
  max_accel_steps_per_s2: 2000.0
  holding_torque_nm: 0.05
  timing:
    min_pulse_width_s: 5.0e-7
    min_step_spacing_s: 5.0e-7
    dir_setup_s: 1.0e-6
    dir_hold_s: 4.0e-6
    source: "LinuxCNC stepper-timing table, L297 row (citing ST's L297 datasheet)"
mechanism:
  kind: independent
gravity_mps2: 0.0
