# Picking with a shift (Sec. 3.5.4, Table 3.3): "an object-picking task in a 7-DoF joint space". At a replanning
# time t_b (every 1 s in closed loop) the model sees the current joint state and the latest cube position (one
# observation) and predicts a ProDMP distribution over the arm's 7 joint targets (the IK's desired joints of the
# demos, with their velocities) from the current command state to the end of the 4 s episode (horizon 4 s on
# the local grid, held after the end; tau 4 s). The gripper is no DoF of the ProDMP: the closed loop closes it
# by the env's rule (`PickShiftEnv.scripted_grip`: while the cube is between the fingers or held). Training
# segments every 5 steps (0.1 s) of the demos.
base: pick.yaml
name: pick_4s
data:
  path: datasets/pick/data
  observation_keys: [obs/joint_pos, obs/joint_vel, obs/object_pos]
  horizon_steps: 200
model:
  mp:
    tau: 4.0
  encoder_hidden: [128, 128, 128]
  mean_hidden: [128, 128, 128]
train:
  epochs: 40
  warmup_epochs: 0.0
  decay_epochs: 0
  final_lr_fraction: 0.0
closed_loop:
  replan_every: 50
