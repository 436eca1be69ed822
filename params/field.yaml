# Parameters of `ros2 run phantom field` (ROS 2 params layout): the package's defaults, read
# from share/phantom/params/ before any --params-file. Every key is optional; a file of yours
# overrides only the keys it names (-p field.rows:=6, -p field.first_turn:=right, ...).
# Variant, conditioning and the grid come from the two models' metadata (they must agree on
# the grid).
field:
  ros__parameters:
    under_canopy_model_dir: phantom        # in a row (LPC-Occupancy: under_canopy)
    row_change_model_dir: row_change_vq    # between rows (VQ-LPC: OOD 0.0; the LPC row_change is 77 % OOD)
    stamped_cmd_vel: false
    base_frame: base_link
    publish_grid: true
    # The row changes' route (phantom_core::row_change_route), fixed from the pose at each
    # row end; side, row end and skip are set per turn by the mission.
    row_change:
      row_spacing_m: 0.76          # measure it: the half circle's diameter and the goal's offset
      exit_past_end_m: 0.5
      goal_inside_m: 2.0           # the hand-over to the under-canopy policy, m inside the next row (trained: 1.0)
      tolerance_m: 0.25
    # The mission (phantom_core::field_mission). Start the robot at the first row's mouth,
    # aligned with it: that heading is the rows' axis.
    field:
      rows: 3                      # rows (corridors) to drive; stops at the end of the last
      first_turn: left             # left | right; the turns alternate
      skip: 0                      # rows skipped at each turn
      row_end:
        free_m: 1.2                # the strips ahead of the last stems free over this, m
        min_row_m: 2.0             # odometry in the row before an end is believed, m
        confirm_ticks: 2
        min_share_of_first_row: 0.7  # later rows end after 70 % of the first row's length
      stuck:
        window_s: 3.0
        min_cmd_v_m_s: 0.1
        min_motion_m: 0.05
      proximity:
        max_ticks: 20              # ticks with a stem within stems.margin_m of the body ...
        window_s: 10.0             # ... within this window
      watch:
        lost_row_m: 1.5
        max_ood_streak: 10
        stale_wait_s: 5.0          # holding on stale inputs this long is an intervention
        row_change_timeout_s: 40.0
        row_change_stray_m: 1.0
        row_change_done_m: 0.4
        row_change_wrong_row_past_m: 0.3  # this far into the next row, > half a spacing off its centre line is the wrong row
        entry_align_rad: 0.15      # at a row's entry, turn to face its centre line first when further off
      recovery:
        backoff_m: 0.3
        backoff_v_m_s: 0.15
        realign_omega_rad_s: 0.4      # turn in place toward the centre line recentre_lookahead_m ahead
        recentre_lookahead_m: 1.0
        realign_tolerance_rad: 0.05
        step_timeout_s: 5.0
        clear_after_m: 3.0
    safety:
      max_v_m_s: 1.2
      max_omega_rad_s: 6.0
