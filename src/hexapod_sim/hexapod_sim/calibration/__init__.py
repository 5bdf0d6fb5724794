"""Kinematic calibration of a 6-UPS from its own logs (Merlet ch. 10, the IK / implicit-loop
method of §10.3; digest seed-ch8-11 §4). Core only: no ROS imports.

* ``identification``: the per-leg model (A_i, B_i, leg offset, optionally a sensor gain), its
  residual and analytic Jacobian, Levenberg-Marquardt, observability (rank, condition number,
  O_1, noise amplification, the unobservable directions by name) and the parameter covariance.
* ``samples``: static poses from an MCAP log (leg readings and tracker poses matched by stamp,
  averaged over each rest).
* ``poses``: calibration poses inside the guard's workspace that maximise O_1, written as a
  trajectory program.
* ``machine``: a seeded perturbation of a preset (the machine as built, for tests and demos)
  and the calibrated preset file.
* ``cli``: the ``calibrate``, ``calibration-poses`` and ``perturb-preset`` commands;
  ``demo``: ``make calibrate-demo``.
"""
