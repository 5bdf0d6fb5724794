# The TSSM with 16 assembly modes of Merlet, Parallel Robots, 2nd ed. 2006, §4.3.1.3. SI units:
# the book's centimetres are converted to metres here, once.
name: merlet_tssm
description: >
  Kinematic example only (no inertia, no actuators): a 6-3 robot whose platform joints coincide in
  pairs (TSSM). At its home pose the direct kinematics has 16 real solutions, the book's Table 4.4
  (8 above the base and their mirror images). For `assembly_modes --preset merlet_tssm` and the
  direct-kinematics tests, not for the plant.
source: >
  Merlet 2006. Anchors: Table 4.3 (seed L2263-L2271, units taken as cm as in the workspace study).
  Home pose: the nominal pose that generated the leg lengths, (0, 0, 20 cm) and z-x-z Euler
  angles (-10, -5, 10) deg (seed L2273). Leg limits: not in the book; a wide range about the home
  lengths (21.7-23.9 cm).

geometry:
  # A_i, base joint centres, base frame (x, y, z), metres. Table 4.3.
  base_points:
    - [-0.097, 0.091, 0.0]
    - [0.097, 0.091, 0.0]
    - [0.1276, 0.039, 0.0]
    - [0.030, -0.130, 0.0]
    - [-0.030, -0.130, 0.0]
    - [-0.1276, 0.039, 0.0]
  # B_i, platform joint centres, platform frame, metres. Table 4.3: B_1 = B_2, B_3 = B_4, B_5 = B_6.
  platform_points:
    - [0.0, 0.073, 0.0]
    - [0.0, 0.073, 0.0]
    - [0.04822, -0.05480722, 0.0]
    - [0.04822, -0.05480722, 0.0]
    - [-0.04822, -0.05480722, 0.0]
    - [-0.04822, -0.05480722, 0.0]
  shared_platform_points: [[1, 2], [3, 4], [5, 6]]
  home_position: [0.0, 0.0, 0.20]          # m (seed L2273)
  home_orientation_zxz: [-0.17453292519943295, -0.08726646259971647, 0.17453292519943295]  # rad

limits:
  leg_length_min: [0.10, 0.10, 0.10, 0.10, 0.10, 0.10]   # m, assumption (wide)
  leg_length_max: [0.35, 0.35, 0.35, 0.35, 0.35, 0.35]   # m, assumption (wide)
