# The demo trajectory of make demo: a pose step, a second pose, a fast tilted circle, home.
# Schema: hexapod_control/trajectory_program.py. SI units; *_deg keys in degrees.
start_time: 0.5
steps:
  - pose: {position: [0.0, 0.0, 0.543], orientation_zxz_deg: [30.0, 8.0, -30.0]}
  - wait: 0.3
  - pose: {position: [0.01, -0.01, 0.528], orientation_zxz_deg: [0.0, 0.0, 10.0]}
  - wait: 0.3
  - circle:
      center: [0.0, 0.0, 0.536]
      radius: 0.015
      tilt_deg: 12.0
      tilt_azimuth_deg: 30.0
      period: 1.5
      turns: 2
      ramp: 0.75
      wobble_deg: 4.0
      torsion_deg: 3.0
      waypoint_dt: 0.01
  - wait: 0.3
  - pose: {position: [0.0, 0.0, 0.533]}
