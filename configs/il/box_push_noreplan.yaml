# Box pushing, "ProDMP without replanning" of Table 3.2: one prediction at t = 0 from the first observations
# (the box pose and the resting rod tip), a ProDMP over the whole 3 s (25 bases per DoF, tau 3 s), executed
# open loop. One sample per demo (the episode start), so many more epochs than the segment configs.
base: box_push.yaml
name: box_push_noreplan
data:
  horizon_steps: 150
  segment_stride: 150
model:
  mp:
    tau: 3.0
train:
  epochs: 600
closed_loop:
  replan_every: 150
