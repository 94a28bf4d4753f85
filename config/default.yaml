# Default trial: the valve, cylinder and load of the paper, tracked on a sine about mid stroke.
# The model section (/**) is read by both nodes so the plant and the controller share one model
# and one clock.
/**:
  ros__parameters:
    spool_mass: 0.05  # [kg] ms
    spool_stiffness: 2.0e+4  # [N/m] ks
    spool_damping: 20.0  # [N*s/m] bs
    spool_travel_limit: 0.001  # [m] z_max
    solenoid_force_limit: 60.0  # [N] F_max
    solenoid_force_constant: 25.0  # [N/A] K_i
    piston_flow_gain: 2.138e-4  # [m^2/(s*Pa^0.5)] kP
    rod_flow_gain: 2.138e-4  # [m^2/(s*Pa^0.5)] kR
    flow_smoothing: 1.0e+4  # [1/m] gamma of (19)-(20); the paper uses 1000, docs/paper.md
    piston_area: 1.140e-3  # [m^2] AP
    rod_side_area: 9.42e-4  # [m^2] AR
    cylinder_length: 0.3  # [m] L in V_P = AP x and V_R = AR (L - x)
    dead_length: 0.025  # [m] Remark 3
    load_mass: 20.0  # [kg] mL
    load_damping: 500.0  # [N*s/m] bL
    load_stiffness: 0.0  # [N/m] kL
    load_force: 200.0  # [N] FL
    bulk_modulus: 1.0e+9  # [Pa] beta_e
    internal_leakage: 1.0e-13  # [m^3/(s*Pa)] Cip
    external_leakage: 1.0e-14  # [m^3/(s*Pa)] Cep
    supply_pressure: 7.171e+6  # [Pa] PS
    tank_pressure: 0.0  # [Pa] PT
    # The model's pressures are gauge; sensor_msgs/FluidPressure is absolute: the plant adds
    # the ambient pressure to what it publishes, the controller subtracts it.
    ambient_pressure: 101325.0  # [Pa]
    # The rig's clocks. time_mode is not set here: a node started by hand runs on wall time
    # (steady-clock timers, as hardware runs), a trial in lockstep (the plant is the clock,
    # advancing once each command arrived; the control rate is then sensor_rate / N).  Set
    # time_mode: wall or lockstep here to fix it for both; scripts/trial --time-mode overrides.
    sensor_rate: 1000.0  # [Hz] sensor topics; the physics advances one period per tick
    control_rate: 1000.0  # [Hz] the control loop and the force command

# The simulated hardware (node hydraulic_plant): how the true plant departs from the model, its
# sensors, rates, watchdog and initial state. Read-only unless marked "runtime".
hydraulic_plant:
  ros__parameters:
    matched: false  # true: integrate the controller's model exactly, ideal sensors with velocities
    current_time_constant: 2.0e-4  # [s] solenoid current loop lag; 0 = none
    integration_step: 2.0e-5  # [s] largest RK4 step of the true plant
    matched_integration_step: 1.0e-4  # [s] largest RK4 step in matched mode
    laminar_pressure_drop: 5.0e+4  # [Pa] orifice flow turns laminar below this drop
    cavitation_pressure: -1.0e+5  # [Pa] gauge floor of the chamber pressures
    end_stop_stiffness: 1.0e+9  # [N/m] piston end stops at the stroke limits
    end_stop_damping: 2.0e+5  # [N*s/m]
    spool_stop_stiffness: 1.0e+7  # [N/m] spool stops at +-z_max
    spool_stop_damping: 1.0e+3  # [N*s/m]
    stop_transition_depth: 1.0e-5  # [m] stop damping grows to full over this depth
    flow_force: false  # add the spool flow force of eq. (7)
    fluid_density: 870.0  # [kg/m^3] rho of eq. (7)
    jet_angle: 69.0  # [deg] phi of eq. (7)
    damping_length: 5.0e-3  # [m] l of eq. (7)
    encoder_resolution: 1.0e-6  # [m] runtime; cylinder encoder count
    lvdt_noise: 1.0e-6  # [m] runtime; standard deviation
    lvdt_bias: 0.0  # [m] runtime
    pressure_noise_fraction: 1.0e-3  # runtime; standard deviation over the full scale
    pressure_bias: 0.0  # [Pa] runtime
    pressure_range_low: 0.0  # [Pa] runtime; transducer range, readings saturate
    pressure_range_high: 1.0e+7  # [Pa] runtime
    current_noise: 1.0e-3  # [A] runtime; standard deviation
    measure_velocities: false  # runtime; also publish the true velocities
    seed: 1  # noise generator seed: the same seed repeats the same noise
    sensor_frames:  # header.frame_id of each stamped sensor topic
      spool_position: spool_position_sensor  # LVDT, spool/position
      cylinder_position: cylinder_position_sensor  # encoder, cylinder/position
      piston_pressure: piston_pressure_sensor  # cylinder/piston_pressure
      rod_pressure: rod_pressure_sensor  # cylinder/rod_pressure
    diagnostics_rate: 10.0  # [Hz]
    command_timeout: 0.02  # [s] runtime; watchdog: no valid command for this long gives 0 N
    initial_piston_position: 0.15  # [m] at rest, valve centred
    lockstep_timeout: 10.0  # [s] of wall time without a command before the plant runs free
    lockstep_duration: 0.0  # [s] simulated: the plant stops there (a trial sets it); 0 = no end
    lockstep_recorder_window: 0.5  # [s] simulated: how far the plant may run ahead of a recorder
    # initial_piston_pressure and initial_rod_pressure default to the pressures that hold the
    # load at rest (2.699e+6 and 3.054e+6 Pa with this model); set them to start elsewhere.
    # What only the plant knows (read-only; these defaults change nothing): factors by which the
    # true plant departs from the shared model (PlantTruth), and piston seal friction
    # (PistonFriction, off). Uncomment and edit to give the controller a wrong model:
    # truth:
    #   piston_flow_gain: 1.0  # true kP / model kP
    #   rod_flow_gain: 1.0  # true kR / model kR
    #   bulk_modulus: 1.0  # true beta_e / model beta_e
    #   load_mass: 1.0  # true mL / model mL
    #   load_damping: 1.0  # true bL / model bL
    #   load_force: 1.0  # true FL / model FL
    #   internal_leakage: 1.0  # true Cip / model Cip
    #   external_leakage: 1.0  # true Cep / model Cep
    # friction:
    #   viscous: 0.0  # [N*s/m] beyond bL
    #   coulomb: 0.0  # [N] sliding friction F_C
    #   breakaway: 0.0  # [N] Stribeck peak F_S near rest; 0 or at least coulomb
    #   stribeck_velocity: 1.0e-2  # [m/s] v_S
    #   smoothing_velocity: 1.0e-3  # [m/s] v_t: friction builds up over this speed through 0

# The controller (node backstepping_controller). "runtime": `ros2 param set` works while it
# runs (validated; a rejected change says why); the rest is read at start-up
# (`ros2 param describe` gives every unit and range).
backstepping_controller:
  ros__parameters:
    # law: the model and control_rate give it (docs/laws.md): backstepping_predictive where
    # control_rate resolves the hydraulic and spool modes it inverts (it does here), else pid.
    # Runtime; backstepping (the paper's, whose Theorem 1 the report checks) |
    # backstepping_paper | pid | backstepping_integral | backstepping_adaptive |
    # backstepping_observer | backstepping_predictive. The estimator.* options default to the
    # configured law's own.
    stale_periods: 20  # a sensor sample older than this many periods is late: the law pauses
    coast_limit: 0.1  # [s] late samples keep the last command this long, then 0 N
    restart_periods: 0  # a longer hold re-seeds the estimator; the reference time runs on
    predict_delay: true  # wall mode: the law runs on the state predicted over the sample's age
    # backstepping.*, pid.* and extension.* default to values derived from the model above and
    # control_rate (BacksteppingTuning, PidGains and ExtensionGains.for_model, docs/laws.md;
    # the PID's feedforward too, pid.model_feedforward: true): a correctly configured cylinder
    # needs none of them here. `ros2 param get` shows the values in use; set one here to
    # override it, e.g.
    # backstepping:
    #   alpha: 150.0  # [1/s] runtime; (29) r = e-dot + alpha e
    reference:
      kind: sine  # runtime; sine | multisine | point_to_point | hold
      amplitude: 0.05  # [m] runtime
      frequency: 0.5  # [Hz] runtime
      offset: 0.15  # [m] runtime; mid stroke
      phase: 0.0  # [rad] runtime
      ramp_time: 1.0  # [s] runtime; C^5 fade-in of the amplitude
