# Default parameters of every hexapod node (`--ros-args --params-file config/hexapod.yaml`).
# SI units: m, rad, s, N, N m, Hz. Node FQNs are /<namespace>/<node>, default namespace hexapod.

/**:
  ros__parameters:
    use_sim_time: true                # the plant's /clock is the time of every node
    robot.preset: inria_left_hand     # config/robots/<name>.yaml (or a path); geometry.* and
                                      # limits.leg_length_* may be overridden below
    timing.mode: lockstep             # 'lockstep' (deterministic, as fast as the graph) or 'realtime'
    timing.rate: 1000.0               # Hz, plant tick rate (every node's period is 1 / rate)

/**/dk_observer:
  ros__parameters:
    observer.tolerance: 1.0e-12       # m, max leg-length error at convergence
    observer.max_iterations: 12
    observer.method: quasi_newton     # or newton
    observer.backend: compiled        # or numpy (reference implementation)
    observer.certify: true            # Kantorovich radius in observer/status
    observer.stale_timeout: 0.1       # s; older measurements are rejected
    observer.status_period: 0.01      # s (sim); and at once on every failure

/**/ik:
  ros__parameters:
    status_period: 0.5                # s (sim)

/**/trajectory:
  ros__parameters:
    trajectory.program: ''            # e.g. demo_program.yaml: steps at absolute sim times
    trajectory.validate: true         # every command verified by the guard over its whole path
    # per-axis limits default to the preset's motion section (m/s, m/s^2, m/s^3; rad/...)

/**/controller:
  ros__parameters:
    controller.mode: computed_torque  # or pd (PD + gravity compensation), hold
    controller.model: pinocchio       # or merlet (the book's analytic model, Merlet 9.3)
    controller.bandwidth: 20.0        # Hz, critically damped task-space error dynamics
    controller.integral_ratio: 0.1    # K_i = ratio * omega^3
    controller.estimate_timeout: 0.01 # s (sim); older estimate -> hold
    controller.reference_timeout: 0.05

/**/plant:
  ros__parameters:
    timing.duration: 0.0              # s of sim time to run (0: until stopped)
    timing.lockstep_timeout: 0.5      # s (wall) to wait for a command in lockstep
    timing.busy_wait: 0.001           # s (wall) of busy-waiting before each realtime tick
    command_timeout: 0.05             # s (sim) without commands -> brake
    integrator: semi_implicit_euler   # or rk4
    recording.enabled: true
    recording.directory: runs
