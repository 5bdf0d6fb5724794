# Default parameters of every hexapod node:
#   ros2 run <pkg> <node> --ros-args --params-file config/hexapod.yaml [-p name:=value ...]
# SI units: m, rad, s, N, N m, Hz. Node FQNs are /<namespace>/<node>, default namespace hexapod.
#
# One wildcard section, with every name prefixed by the node that reads it (observer.*,
# controller.*, plant.*, ...) or shared by all (robot.*, geometry.*, limits.*, timing.*). Why not
# one section per node: rcl applies a node-specific section of a params file *after* the command
# line's -p rules when the file also has a /** section, so `-p timing.duration:=5` would silently
# do nothing. With a single /** section, -p always wins, and a second params file with /**/<node>
# sections (what `bringup --set` writes) overrides per node.

/**:
  ros__parameters:
    # --- every node --------------------------------------------------------------------------
    # The plant's ticks are the graph's time: every message carries its tick's stamp and every
    # loop node is event-driven on those stamps. No node needs a /clock time source, and each one
    # would cost a callback per tick; set it true for a node whose logs should show sim time
    # (dk_observer then also rejects measurements older than observer.stale_timeout).
    use_sim_time: false
    robot.preset: inria_left_hand     # config/robots/<name>.yaml (or a path); geometry.* and
                                      # limits.leg_length_* override the preset's values
    timing.mode: lockstep             # 'lockstep' (deterministic, as fast as the graph) or 'realtime'
    timing.rate: 1000.0               # Hz, plant tick rate (every node's period is 1 / rate)

    # --- dk_observer ---------------------------------------------------------------------------
    observer.tolerance: 1.0e-12       # m, max leg-length error at convergence
    observer.max_iterations: 12
    observer.method: quasi_newton     # or newton
    observer.backend: compiled        # or numpy (the reference implementation)
    observer.certify: true            # Kantorovich radii and the tracking-safety test (Merlet
                                      # 4.6.1.3): an estimate is certified when its uniqueness
                                      # ball holds the last certified pose plus the motion bound
    observer.uncertified: hold        # an uncertified estimate: hold (withheld; the controller
                                      # holds, the guard stops) or publish (sent, WARN status)
    observer.recertify_gap: 1.0       # s: a refusal after lost samples, the last certified one at
                                      # most this old, is certified again by continuation from it
    # observer.velocity_max: 6 floats, m/s and rad/s per axis, the motion bound (default: the
    #   preset's motion.velocity_max); observer.certificate_length: m/rad (0: chosen at home)
    observer.stale_timeout: 0.1       # s behind /clock (needs use_sim_time); then rejected
    observer.status_period: 0.05      # s (sim); and at once on every failure
    observer.max_stamp_gap: 10.0      # s: a measurement further ahead of the newest one solved is
                                      # rejected (older ones too); 3 in a row that form a stream
                                      # are followed (the plant restarted)

    # --- ik ------------------------------------------------------------------------------------
    ik.status_period: 0.5             # s (sim)

    # --- guard ---------------------------------------------------------------------------------
    guard.state_period: 0.1           # s (sim) between guard/state messages; also on change
    # the limits of every layer come from the robot preset (limits, workspace sections)

    # --- trajectory ----------------------------------------------------------------------------
    trajectory.program: ''            # e.g. demo_program.yaml: steps at absolute sim times
    trajectory.validate: true         # every command verified by the guard over its whole path
    trajectory.stamp_ahead: 10.0      # s: a command stamped further ahead of the graph clock is
                                      # rejected (another clock: a wall clock is decades ahead)
    trajectory.stamp_behind: 1.0      # s: ... or further behind it (stale); stamp 0 = now
    trajectory.command_period: 0.01   # s (sim), realtime: at most one plan per period, the newest
                                      # command; those it overtook are answered 'superseded'
    # per-axis limits default to the preset's motion section (m/s, m/s^2, m/s^3; rad/...):
    # trajectory.velocity_max, trajectory.acceleration_max, trajectory.jerk_max (6 floats each)

    # --- controller ----------------------------------------------------------------------------
    controller.mode: computed_torque  # or pd (PD + gravity compensation), hold
    controller.model: pinocchio       # or merlet (the book's analytic model, Merlet 9.3)
    controller.bandwidth: 20.0        # Hz, critically damped task-space error dynamics
    controller.integral_ratio: 0.1    # K_i = ratio * omega^3
    controller.hold_bandwidth: 10.0   # Hz, the leg hold of the watchdog and of hold mode
    controller.interval_limit: 0.35   # rad: most omega * tau, tau = 1.5 * (interval between
                                      # answered ticks) - tick: answering late, the bandwidths
                                      # fall as 1 / tau (softer, not unstable)
    controller.estimate_timeout: 0.01 # s (sim); an older estimate -> hold
    controller.reference_timeout: 0.05 # s (sim); an older reference -> hold
    controller.measurement_timeout: 0.2 # s (steady clock), realtime: no measurement -> hold; 0 off
    controller.join_position_tolerance: 0.001   # m; a controller restarted on a running loop
    controller.join_orientation_tolerance: 0.01 # rad  this far from the reference holds
    controller.max_stamp_gap: 10.0    # s: a measurement or reference further ahead is refused
    controller.resume_timeout: 1.0    # s (sim): controller/reset waits this long for the reference
                                      # to restart at the measured pose, else stays held
    controller.brake_timeout: 0.05    # s (sim), = plant.command_timeout: no answer for this long
                                      # (host stall, starved loop): the plant braked -> hold
    controller.max_following_error: 0.01   # m, computed_torque: a larger error -> hold (0: off);
                                           # an uncalibrated machine starts mm off (4.5 mm seen)
    controller.max_following_angle: 0.1    # rad, likewise (22.5 mrad seen at such a start)
    # controller.wait_for_reference: auto   # wait for the tick's reference in lockstep
    # model.payload_mass, model.payload_com: the controller's own payload estimate (kg, m)

    # --- plant ---------------------------------------------------------------------------------
    timing.duration: 0.0              # s of sim time to run (0: until stopped)
    timing.lockstep_timeout: 0.5      # s (wall) to wait for a command in lockstep, then a miss
    timing.busy_wait: 0.001           # s (wall) of busy-waiting before each realtime tick
    timing.warmup: 0.1                # s (sim): realtime starts with this much lockstep, not
                                      # counted (first-call costs of compiled kernels)
    timing.clock_after_answer: true  # realtime: /clock t_k once tick k is answered
    timing.pace_timeout: 0.005        # s (sim), realtime: while a measurement is unanswered, hold
                                      # the next ones back this long at most (0: every tick)
    timing.start_timeout: 120.0       # s (wall) to wait for the loop to close at start
    plant.command_timeout: 0.05       # s (sim) without commands -> brake
    plant.release_lag: 0.01           # s (sim): only a command answering a braked measurement at
                                      # most this old releases the brake (commands, plant/reset)
    plant.end_stops: true             # limit switches at the stroke ends: brake, latched until
                                      # plant/reset (std_srvs/Trigger)
    plant.integrator: rk4             # Runge-Kutta-Munthe-Kaas 4 (or semi_implicit_euler: 3x faster,
                                      # but its O(dt) error is ~1 um on the demo circle)
    plant.diagnostics_period: 0.5     # s (sim) between /diagnostics
    plant.markers_period: 0.05        # s (sim) between visualization/markers (0: off)
    recording.enabled: true           # MCAP of every topic of the namespace, /clock, /diagnostics
    recording.directory: runs         # runs/<UTC stamp>.mcap unless recording.path is set
    # payload.mass, payload.com: the true payload (kg, m); actuator.*, sensors.*: see the node
    plant.tracker.rate: 0.0           # Hz, the simulated laser tracker on platform/pose_measured
                                      # (0: off; a whole number of ticks apart)
    plant.tracker.noise_position: 0.0     # m, standard deviation of each coordinate
    plant.tracker.noise_orientation: 0.0  # rad, standard deviation about each base axis
    plant.tracker.position_only: false    # no orientation (identity quaternion, variance 1e9)
    # plant.true.preset (a preset file), plant.true.base_points / platform_points (18 floats, m),
    # plant.true.leg_offsets (6, m), plant.true.sensor_gains (6): the machine as built, which the
    # plant simulates (default: geometry.*); README "Calibrating a machine"

    # --- foxglove (the live view: bringup --with foxglove) --------------------------------------
    foxglove.address: 127.0.0.1       # bind address (0.0.0.0: every interface, unauthenticated)
    foxglove.port: 8765               # ws://<address>:<port> (0: any free port, logged)
    foxglove.discovery_period: 1.0    # s (wall) between graph scans for new topics
    foxglove.poll_period: 0.02        # s (wall) between takes of the topics clients subscribe to
    foxglove.depth: 500               # messages kept per topic between two takes
