# Stage II task settings (`phantom train stage2 --task-params FILE`, `phantom eval
# --task-params FILE`): the defaults, which the bundled models were trained and are evaluated
# with. `phantom train stage1 --mode twin --task-params FILE` reads the twin's part of the
# randomization (slip, force, impulses) from the same file. Every key is optional; a file of
# yours overrides only the keys it names.
rewards:                       # reward per occurrence of each term; 0 switches a term off
  waypoint_reached: 1.0        # waypoint: each waypoint reached (eq. 4, r^g)
  waypoint_missed: -1.0        # waypoint: one not reached in time, ends the episode (r^t)
  reversing: 0.0               # row change: each step commanded backwards (eq. 6, -w_a)
  route_waypoint: 0.0          # row change: each route waypoint reached before the goal
  collision: -1.0              # grid tasks: a stem or obstacle touched, ends the episode (r^c)
  goal_reached: 1.0            # grid tasks: the goal region reached, ends the episode (r^g)
  time_out: -1.0               # grid tasks: time limit passed or strayed from the route (r^t)
  out_of_support: 0.0          # each step whose decoded command no expert gave (ood_support.json)
randomization:                 # drawn uniformly per episode from [min, max]
  v_efficiency: [0.85, 1.0]    # wheel slip of forward speed
  omega_efficiency: [0.8, 1.0] # wheel slip of yaw rate
  force_x_n: [-3.0, 3.0]       # constant external force, world x
  force_y_n: [-3.0, 3.0]       # and y
  impulse_probability: 0.01    # a sudden yaw-rate kick, per 0.1 s control step
  impulse_yaw_rate_rad_s: [-0.5, 0.5]
  lidar_noise_std_m: 0.02      # grid tasks: range noise
  lidar_dropout: 0.05          # grid tasks: share of beams lost
  field_offset_m: [-2.0, 2.0]  # the field's origin, x and y
  row_heading_rad: [-3.14, 3.14]
  row_spacing_m: [0.70, 0.82]
  row_curvature_per_m: [-0.02, 0.02]
  obstacle_diameter_m: [0.05, 0.15]
  obstacle_lateral_offset_m: 0.25
  # The robot's dynamics, drawn per episode unless the twin (--twin, sysid's) gives the
  # parameter an interval, which is drawn instead; null keeps the twin's value.
  # stage2_task_wide.yaml sets the ranges the robots sysid returns span.
  yaw_gain: null               # omega_gain.gain
  speed_gain: null             # multiplies v_efficiency
  lag_tau_s: null              # first_order_lag tau_v_s and tau_omega_s, each drawn
  transport_delay_s: null      # transport_delay.delay_s
  lr_asymmetry: null           # right wheels at (1 + e) of the left ones' speed
  yaw_bias_rad_s: null         # yaw_bias.bias_rad_s
  side_slope_deg: null         # a world force m g sin(slope), direction drawn
  waypoint_tolerance_m: [0.3, 0.3] # waypoint task: reached within this, m (the node's tolerance_m)
  spawn_lateral_m: 0.08        # under-canopy: spawn offset from the corridor's centre, up to, m
  spawn_heading_rad: 0.15      # under-canopy: spawn heading off the rows, up to, rad
obstacles: 0                   # obstacles per under-canopy field
row_length_m: 6.0              # grid tasks' row length
