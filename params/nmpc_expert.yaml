# NMPC waypoint-following expert (phantom_core::expert::NmpcExpertParams). Six configurations,
# as the thesis's six NMPC experts; a field left out takes its NmpcSettings default
# (dt_s 0.2, horizon 15, v_ref_m_s 0.6, v_max_m_s 1.2, omega_max_rad_s 6.0, ...).
nmpc_expert:
  ros__parameters:
    config: baseline
    # true: predict with params/twin.yaml's effects, e.g. after `phantom sysid` (first_order_lag,
    # transport_delay, omega_gain, yaw_bias, lr_asymmetry, speed_slip), and bound the commands by
    # its velocity_limit and acceleration_limit, instead of each configuration's own `model`. The
    # bundled models were trained on demonstrations recorded with false.
    model_from_twin: false
    configs:
      # The TerraSentia reference MPC: dt 0.2 s, horizon 15, v_ref 0.6 m/s.
      baseline:
        dt_s: 0.2
        horizon: 15
        v_ref_m_s: 0.6
      # Slow and careful: tight rows, dense canopy.
      slow:
        v_ref_m_s: 0.4
        max_accel_m_s2: 1.0
        w_position: 15.0
      # Fast: open rows; longer horizon so the preview covers the same distance.
      fast:
        v_ref_m_s: 0.9
        horizon: 20
        w_heading: 2.0
      # Long horizon: smoother corners.
      long_horizon:
        horizon: 30
        w_terminal_position: 10.0
      # Smooth: heavy input-rate penalties, gentle accelerations.
      smooth:
        w_dv_cmd: 5.0
        w_domega_cmd: 2.0
        max_angular_accel_rad_s2: 4.0
      # Tight waypoint tolerance (the thesis's critical configuration).
      tight_tolerance:
        goal_tolerance_m: 0.05
        w_position: 20.0
        w_terminal_position: 40.0
