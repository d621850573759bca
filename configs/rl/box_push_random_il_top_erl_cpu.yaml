# TOP-ERL fine-tuning of the random-target episodic IL policy (--init RUN) on the box-pushing benchmark,
# next to box_push_random_il_tce_cpu.yaml: the same task, controller (env.pd: teleop), context and ProDMP; TOP-ERL's
# own settings and the protection of the imitation as box_push_il_top_erl_cpu.yaml (8 episodes per iteration,
# critic warm-up: policy updates from iteration 10). 1 M env steps = 1,250 iterations x 8 episodes x 100 steps.
base: box_push_il_top_erl_cpu.yaml
name: box_push_random_il_top_erl_cpu
algo: top_erl
env:
  id: mpil/BoxPushingDense-v0
  context: [14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 0, 1, 2, 3, 4, 5, 6]
  eval_every: 40
mp:
  tau: 2.0
train:
  iterations: 1250
