# One to three noisy views aggregated (Sec. 3.5.2, Fig. 3.7, Table A.2): the loss averages the predictions
# from the first one, two and three views (views shuffled per sample and batch).
base: three_step_digit.yaml
name: noisy_digit_prodmp
data:
  replan_fractions: []
  labels: []
