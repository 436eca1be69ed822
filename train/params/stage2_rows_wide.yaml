# Under-canopy rows as real fields have them (`phantom train stage2 --task-params FILE`,
# `phantom eval --task-params FILE`): spacing 0.55–0.9 m (the labelled `train1` scans'
# rows are 0.60–0.66 m apart) and spawns turned up to ±0.4 rad off the rows (half of those
# scans are beyond the defaults' ±0.15 rad). Every other key is the defaults'
# (stage2_task.yaml).
randomization:
  row_spacing_m: [0.55, 0.9]
  spawn_lateral_m: 0.12
  spawn_heading_rad: 0.4
