# Twin parameters (phantom_core::twin::TwinParams). Read by the simulator, training and the
# nmpc_expert; `phantom sysid --out params/twin.yaml` rewrites it with calibrated values.
# These are the documented defaults: placeholders from the TerraSentia's public model and
# typical skid-steer behaviour until sysid measures the robot.
twin:
  ros__parameters:
    # Integration step, s (RK4, fixed).
    dt_s: 0.02
    # Effect chain, in order (order matters within a stage: command, rate, body, post).
    effects: [velocity_limit, omega_gain, yaw_bias, first_order_lag, acceleration_limit]
    velocity_limit:
      v_min_m_s: -1.2
      v_max_m_s: 1.2
      omega_max_rad_s: 6.0
    # Achieved / commanded yaw rate (skid-steer: ~1/1.1 .. 1/1.9).
    omega_gain:
      gain: 0.7
    # Constant yaw-rate offset, rad/s, + = pulls left.
    yaw_bias:
      bias_rad_s: 0.0
    # Actuator time constants, s (0 = ideal on that axis).
    first_order_lag:
      tau_v_s: 0.25
      tau_omega_s: 0.2
    acceleration_limit:
      a_max_m_s2: 2.0
      alpha_max_rad_s2: 10.0
    # Not in the default chain; domain randomization sets them per episode.
    wheel_slip:
      v_efficiency: 1.0
      omega_efficiency: 1.0
    external_force:
      force_x_n: 0.0
      force_y_n: 0.0
      mass_kg: 14.5
      lateral_compliance_m_s_n: 0.005
