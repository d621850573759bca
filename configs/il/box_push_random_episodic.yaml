# The episodic IL policy of the RL benchmark (issue 32): box pushing with random box *and* target poses
# (mpil/BoxPushingDense-v0 settings, 2 s; demos: `mpil build-dataset box-push --target random`). From the
# observations at the episode start (box pose, target pose, the arm's joints) to a Gaussian over the ProDMP
# parameters of the whole 2-s episode in joint space, tracked through the operator's stiff PD (the RL configs
# box_push_random_il_*.yaml: env.pd teleop). Otherwise box_push_episodic.yaml: 25 bases, MSE of the mean, no
# weight decay; tau and the horizon are the 2-s episode's. The ProDMP settings must equal the RL config's mp.
base: box_push_episodic.yaml
name: box_push_random_episodic
data:
  path: datasets/box_push_random/data
  observation_keys: [obs/box_pos, obs/box_quat, obs/target_pos, obs/target_quat, obs/joint_pos]
  horizon_steps: 99
  segment_stride: 100
model:
  mp: {tau: 2.0}
train:
  epochs: 300
closed_loop:
  replan_every: 99
