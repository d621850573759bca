# Picking with a shift in the TCP's task space: run H of docs/notes/2026-12-15-pick-joint-space.md (pick.yaml
# with 3 x 128 layers: 1 s horizon, replanning every 0.2 s, 500 demos) predicting the operator's x-y-z TCP
# command instead of the IK's 7 joint targets. The closed loop sends each planned point through the operator's
# own IK (mink) and joint PD, and the gripper follows the env's scripted rule as in joint space. The dissertation
# plans in joint space; there H's mean plans stop ~1.3 cm above the cube, just outside the gripper rule's 1 cm
# gate, until the layers are 3 x 512 (pick.yaml); in the task space 3 x 256 suffice (docs/results/pick.md).
# Wider, longer than H: 3 x 256 hidden layers for the encoder and the mean decoder, 80 epochs (with H's 128s and
# 40 epochs 58-68 % / 56-66 %; docs/notes/2026-12-23-pick-task-space-and-width.md has the steps between).
base: pick.yaml
name: pick_xyz
data:
  target: ['operator/command[0:3]']
  target_vel: [operator/command_vel]
model:
  mp:
    num_dof: 3
  encoder_hidden: [256, 256, 256]
  mean_hidden: [256, 256, 256]
closed_loop:
  space: xyz
