# IL -> RL on the TCE / TOP-ERL box-pushing benchmark (issue 32): TCE fine-tuning of the random-target episodic
# IL policy (configs/il/box_push_random_episodic.yaml, --init RUN) on mpil/BoxPushingDense-v0 (random box and
# target, 2 s, dense reward). Controller: the operator's stiff joint PD the demos were recorded with
# (env.pd: teleop), for every row of the comparison, from-scratch rows included (the demos replay 0/30 through
# the reference's soft gains, docs/rl.md). Context: box position and quaternion, target position and quaternion,
# the arm's joints (the IL observation keys in that order). The ProDMP is the IL model's (25 bases per joint,
# tau = the 2-s episode). Budget and protection of the imitation as box_push_il_tce_cpu.yaml (initial std 0.05,
# no entropy lower bound); 1 M env steps = 313 iterations x 32 episodes x 100 steps.
base: box_push_il_tce_cpu.yaml
name: box_push_random_il_tce_cpu
algo: tce
env:
  id: mpil/BoxPushingDense-v0
  context: [14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 0, 1, 2, 3, 4, 5, 6]
  eval_every: 10
mp:
  tau: 2.0
train:
  iterations: 313
