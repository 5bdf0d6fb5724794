# A PI H-811.I2 class miniature precision hexapod. SI units.
name: pi_h811
description: >
  Industrial-size preset: the strut geometry of Physik Instrumente's H-811.I2 as published in PI's
  own ROS driver, with leg limits derived from PI's per-axis travel ranges.
source: >
  Anchors and travel ranges: PI-PhysikInstrumente/PI_ROS_Driver,
  pi_hexapod_description/cfg/H-811.i2.yaml (already in m and rad, "line N" comments refer to PI's
  hexapod data file); see reference/peers.md §1.1. PI puts the origin in the platform plane with
  the base anchors at z = -88.326097 mm; here the base anchors are at z = 0 and the home position
  is z = 88.326097 mm, the same geometry. axis_0..axis_5 are leg_1..leg_6. Leg limits: the
  smallest range that reaches PI's single-axis travel ends (X +-17, Y +-16, Z +-6.5 mm,
  U/V +-10 deg, W +-21 deg, rotation order U, V, W), 86.92..99.51 mm, widened by 0.3 mm. PI's
  effort_limit 300 and vel_max_xyz 5 mm/s are used for the leg force and speed. Platform inertia:
  an aluminium ring 9 mm thick, radii 25/50 mm (PI's platform dimensions) = 0.143 kg. Strut masses,
  payload and joint ranges are assumptions marked as such.

geometry:
  base_points:                       # m, base frame
    - [0.055773843, 0.012801635, 0.0]
    - [-0.016800381, 0.054702383, 0.0]
    - [-0.038973463, 0.041900747, 0.0]
    - [-0.038973463, -0.041900748, 0.0]
    - [-0.016800381, -0.054702383, 0.0]
    - [0.055773843, -0.012801635, 0.0]
  platform_points:                   # m, platform frame
    - [0.029355221, 0.025682309, 0.0]
    - [0.007563921, 0.038263522, 0.0]
    - [-0.036919143, 0.012581213, 0.0]
    - [-0.036919143, -0.012581213, 0.0]
    - [0.007563922, -0.038263522, 0.0]
    - [0.029355222, -0.025682309, 0.0]
  home_position: [0.0, 0.0, 0.088326097]   # m; legs 93.088 mm here
  home_orientation_zxz: [0.0, 0.0, 0.0]

limits:
  leg_length_min: [0.0866, 0.0866, 0.0866, 0.0866, 0.0866, 0.0866]   # m
  leg_length_max: [0.0998, 0.0998, 0.0998, 0.0998, 0.0998, 0.0998]   # m
  leg_velocity_max: 0.005       # m/s (PI vel_max_xyz)
  leg_acceleration_max: 0.2     # m/s^2, assumption
  leg_force_max: 300.0          # N (PI effort_limit)
  base_joint_half_angle: 0.5235987755982988      # rad (30 deg), assumption
  platform_joint_half_angle: 0.5235987755982988  # rad (30 deg), assumption
  joint_neutral_axes: home
  leg_radius: 0.007             # m (PI strut collision cylinders: radius 14 mm around the axis
                                # of both halves; the thinner upper strut is taken)

workspace:                      # PI's travel ranges
  position_box_min: [-0.017, -0.016, 0.081826097]   # m
  position_box_max: [0.017, 0.016, 0.094826097]     # m
  tilt_max: 0.1745346705        # rad (U/V 10 deg)
  torsion_max: 0.3665208882     # rad (W 21 deg)

inertia:
  gravity: [0.0, 0.0, -9.81]
  platform:
    mass: 0.143
    com: [0.0, 0.0, 0.0045]     # m, mid-thickness above the joint plane
    inertia: [0.000113, 0.000113, 0.000223]
  payload:                      # assumption: a 0.5 kg optic mount, COM 30 mm above the platform
    mass: 0.5
    com: [0.0, 0.0, 0.030]
    inertia: [0.00025, 0.00025, 0.0002]
  leg:                          # assumption: 60 g motor half, 30 g spindle half
    cylinder:
      mass: 0.060
      com: [0.0, 0.0, 0.030]
      inertia: [0.000012, 0.000012, 0.000003]
    rod:
      mass: 0.030
      com: [0.0, 0.0, -0.025]
      inertia: [0.000004, 0.000004, 0.000001]

actuator:
  force_max: 300.0
  viscous_friction: 0.0
  coulomb_friction: 0.0

sensors:
  length_resolution: 1.0e-8     # m, assumption (PI quotes tens of nm incremental motion)
  force_accuracy: 0.05          # N, assumption

motion:
  velocity_max: [0.005, 0.005, 0.005, 0.05, 0.05, 0.05]
  acceleration_max: [0.05, 0.05, 0.05, 0.5, 0.5, 0.5]
  jerk_max: [1.0, 1.0, 1.0, 10.0, 10.0, 10.0]
