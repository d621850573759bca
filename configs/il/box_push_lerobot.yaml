# Box pushing on what a LeRobot export of the demos carries (`mpil export lerobot` as in docs/guides/lerobot.md):
# the rod tip position and velocity and the env observation (joints, box and target pose) instead of the box
# pose alone, and the command's velocity from finite differences; the model is box_push.yaml's. This is the
# mpil side of the ProDMP-through-LeRobot comparison (`--policy.type=prodmp` trains the same model on the export).
base: box_push.yaml
data:
  observation_keys: [obs/ee_vel, obs/state, obs/ee_pos]
  target_vel: []
