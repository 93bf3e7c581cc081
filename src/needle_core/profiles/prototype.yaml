# The prototype of Ch 5-6: a carrier on the forward stage plus two revolute
# links, 0.20 m in all, one swim-wave motor driving both joints through the
# closed-loop bar mechanism. Units are SI and named in every key.
name: prototype
description: "Ch 5-6 prototype: carrier + 2 revolute links, 0.20 m, one swim-wave motor (bar linkage)"
geometry:
  # "Total length of three links is 20 cm" (Ch 3.3, 6.1.1); equal lengths assumed
  # (no drawing dimensions survive in the text).
  carrier_length_m: 0.0666666666666667
  link_lengths_m: [0.0666666666666667, 0.0666666666666667]
  # "7cm x 15cm" in the text is 7 mm x 15 mm: Ch 7 gives the 15 mm width.
  section_width_m: 0.015
  section_thickness_m: 0.007
material:
  # The text's "2.7 kg/mm^3" is aluminium's 2700 kg/m^3; E = 70000 MPa (Ch 3.3).
  density_kg_per_m3: 2700.0
  youngs_modulus_pa: 7.0e+10
carrier_extra_mass_kg: 0.0
limits:
  # Order: insertion (m), theta2 (rad), theta3 (rad). The 5 cm stroke is Ch 6's
  # 5000 steps at 10 um per step; the joint ranges are an assumption (the thesis
  # gives none) kept well inside the bars' travel.
  position_min: [0.0, -0.3, -0.6]
  position_max: [0.05, 0.3, 0.6]
  velocity_max: [0.02, 0.5, 1.0]
  acceleration_max: [0.05, 2.0, 4.0]
stage:
  motor: "Oriental Motor PK265"
  driver: "CMD2120P"
  full_step_deg: 1.8
  # Assumed 10 um per full step: Ch 6's 5000 steps against Eq 3.8's 5 cm.
  travel_per_full_step_m: 1.0e-5
  microsteps: 1
  max_step_rate_hz: 2000.0
  max_accel_steps_per_s2: 5000.0
  # Table 6.1 prints "Possible Thrust 0.53N"; 0.53 is the order of the PK26x
  # holding torque in N m (docs/thesis-errata.md). Thrust = 2 pi eta T / lead.
  holding_torque_nm: 0.53
  lead_m: 0.002
  # Assumed efficiency of a plain lead screw (no datasheet for the stage).
  screw_efficiency: 0.3
  thrust_model: torque
  thesis_thrust_n: 0.53
  timing:
    # No datasheet figure found for the CMD2120P: LinuxCNC's stepper-timing
    # guidance uses 20 us for every value of an unknown drive.
    min_pulse_width_s: 2.0e-5
    min_step_spacing_s: 2.0e-5
    dir_setup_s: 2.0e-5
    dir_hold_s: 2.0e-5
    source: "LinuxCNC stepper timing, unknown-drive rule (20 us); no CMD2120P figure found"
swim:
  motor: "STEP-SYN 103-540-26"
  driver: "L297 + L298N"
  full_step_deg: 1.8
  # Ch 6.2: one LabVIEW command unit measured as 2.1 degrees of the motor.
  command_unit_deg: 2.1
  microsteps: 1
  # Assumed: a small permanent-magnet stepper on 4 V; no rate curve in the thesis.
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
  kind: bar_linkage
  # Crank holes 8 mm apart on the motor disk (Ch 6.1.2): 4 mm crank radius.
  crank_radius_m: 0.004
  # Slot centre line 4 mm from each revolute joint (Ch 6.1.1).
  moment_arm_m: 0.004
  # The last joint turns furthest; Appendix A's values rise 1:2:3 along the chain.
  joint_ratios: [1.0, 2.0]
  # Model: theta_j = ratio_j * gain * atan((r/a) sin(phi)) (needle_core.mechanism).
  # gain and backlash fitted by needle_core.mechanism.fit_calibration (step_unit
  # 'full_step': 50 commands = 50 x 1.8 deg = the quarter turn to the crank's dead
  # centre) to Ch 6.2.3.1's reported mean vectors: 2.9 mm (clockwise run, slack
  # taken up) and 2.4 mm (counter-clockwise run after a reversal). Magnitudes fit
  # exactly; directions do not (docs/errata/mechanism-motors.md). With the 2.1 deg
  # LabVIEW unit instead: gain 0.0141596, backlash 1.00282 rad.
  calibration_gain: 0.013847111270153757
  backlash_rad: 0.7072285219671376
  tolerance_rad: 1.0e-4
  calibration_source: "fit to Ch 6.2.3.1 reported vectors (2.9 mm CW @ 63 deg, 2.4 mm CCW @ 171 deg), 50 full steps of 1.8 deg; needle_core.mechanism.fit_calibration"
gravity_mps2: 0.0
