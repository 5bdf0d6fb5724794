# INRIA "left hand" class 6-UPS (Merlet, Parallel Robots, 2nd ed. 2006). SI units throughout:
# the book's centimetres are converted to metres here, once.
name: inria_left_hand
description: >
  Table 5.1 geometry, "close to the INRIA left hand" (a small electric 6-UPS with a force sensor
  in every leg), with the book's leg-length range and the inertial parameters of its dynamics
  examples.
source: >
  Merlet 2006. Anchors: Table 5.1 (seed L3306-L3314). Home pose (0, 0, 53.3 cm), zero orientation:
  §4.6.1.4 (seed L2716). Leg lengths 50-57 cm: §7.5.6 (seed L4654); the book also quotes a 2 cm
  stroke (L1236) and a 3 cm stroke (L4462), both too short for its own 50-57 cm example, so the
  50-57 cm range is used. Leg force bound 300 N: §8.2.5 (seed L5011). Platform mass 1 kg and
  inertia 400 kg cm^2: §9.6.1 (seed L5482). Sensor accuracy 1/100 mm: §5.4.2.2 (seed L3316).
  Joint cone half-angle 45 deg: the Hephaist Seiko joints cited in §2.4.1 (seed L988-L990).
  Leg masses, radii, friction: not in the book; the values below are assumptions for a leg of
  this size and are marked so.

geometry:
  # A_i, base U-joint centres, base frame (x, y, z), metres. Table 5.1.
  base_points:
    - [-0.12758, 0.03902, 0.0]
    - [-0.09758, 0.09098, 0.0]
    - [-0.03000, -0.13000, 0.0]
    - [0.03000, -0.13000, 0.0]
    - [0.09758, 0.09098, 0.0]
    - [0.12758, 0.03902, 0.0]
  # B_i, platform S-joint centres, platform frame, metres. Table 5.1.
  platform_points:
    - [-0.078218, -0.01052, 0.0]
    - [-0.03000, 0.07300, 0.0]
    - [-0.048218, -0.06248, 0.0]
    - [0.048218, -0.06248, 0.0]
    - [0.03000, 0.07300, 0.0]
    - [0.078218, -0.01052, 0.0]
  home_position: [0.0, 0.0, 0.533]        # m; all legs 0.537568 m here
  home_orientation_zxz: [0.0, 0.0, 0.0]   # rad, the book's (psi, theta, phi)

limits:
  leg_length_min: [0.50, 0.50, 0.50, 0.50, 0.50, 0.50]   # m (L4654)
  leg_length_max: [0.57, 0.57, 0.57, 0.57, 0.57, 0.57]   # m (L4654)
  leg_velocity_max: 0.15        # m/s, assumption (not in the book)
  leg_acceleration_max: 5.0     # m/s^2, assumption
  leg_force_max: 300.0          # N (L5011: the leg force sensors bound the joint forces)
  base_joint_half_angle: 0.7853981633974483      # rad (45 deg cone about the joint's neutral axis)
  platform_joint_half_angle: 0.7853981633974483  # rad
  # Neutral axes of the passive joints: the leg direction at the home pose (Masory: the workspace
  # is largest when the joints' main axes follow the legs at mid-stroke, seed L4559).
  joint_neutral_axes: home
  leg_radius: 0.012             # m, assumption; interference needs distance >= 2 * radius

# User workspace (the first guard layer), around the home pose.
workspace:
  position_radius: 0.04         # m, cylinder about the vertical through the home position
  position_z_min: 0.500         # m
  position_z_max: 0.565         # m
  tilt_max: 0.5235987755982988  # rad (30 deg), angle between platform z and base z
  torsion_max: 0.7853981633974483  # rad (45 deg), rotation about the platform normal

inertia:
  gravity: [0.0, 0.0, -9.81]    # m/s^2 (the book does not state g; 9.81 reproduces its 1.65 N)
  platform:                     # §9.6.1: m = 1 kg, I = 400 kg cm^2 = 0.04 kg m^2, G = C
    mass: 1.0                   # kg
    com: [0.0, 0.0, 0.0]        # m, platform frame
    inertia: [0.04, 0.04, 0.04] # kg m^2 about the COM, platform axes
  payload:                      # none by default; the mismatch tests add one
    mass: 0.0
    com: [0.0, 0.0, 0.0]
    inertia: [0.0, 0.0, 0.0]
  leg:                          # assumption: a small electric actuator
    cylinder:                   # motor and screw housing, turns with the U joint
      mass: 0.40                # kg
      com: [0.0, 0.0, 0.15]     # m from A_i along the leg
      inertia: [0.0030, 0.0030, 0.00008]  # kg m^2 about its COM, leg axes (z along the leg)
    rod:                        # slides in the cylinder, ends at B_i
      mass: 0.15                # kg
      com: [0.0, 0.0, -0.12]    # m from B_i (negative: toward A_i)
      inertia: [0.00078, 0.00078, 0.00002]

actuator:
  force_max: 300.0              # N, saturation
  viscous_friction: 0.0         # N s/m (ideal by default; plant parameters can set it)
  coulomb_friction: 0.0         # N

sensors:
  length_resolution: 1.0e-5     # m (1/100 mm, L3316)
  force_accuracy: 0.15          # N (L5028)

# Default trajectory limits per axis (x, y, z in m/s..., rx, ry, rz in rad/s...).
motion:
  velocity_max: [0.08, 0.08, 0.08, 0.6, 0.6, 0.6]
  acceleration_max: [1.5, 1.5, 1.5, 10.0, 10.0, 10.0]
  jerk_max: [40.0, 40.0, 40.0, 300.0, 300.0, 300.0]
