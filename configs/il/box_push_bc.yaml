# Box pushing, per-step behaviour cloning of Table 3.2: an MLP from the current observation (box pose, rod
# tip position and velocity) to the next x-y command, MSE; replanned every control step (no distribution,
# so mean execution only).
base: box_push.yaml
name: box_push_bc
data:
  history_steps: 1
  horizon_steps: 1
model:
  type: bc
  mp:
    tau: 3.0
    init: predicted
  chol_hidden: [256, 256, 256, 256]
  noise_var: 0.01
closed_loop:
  replan_every: 1
  modes: [mean]
