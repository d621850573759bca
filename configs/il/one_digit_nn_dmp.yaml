# Baseline NN-DMP (Table A.1): the same network predicts DMP start, weights and goals (54 values), the DMP is
# integrated numerically (explicit Euler on the 100 Hz grid), loss MSE of the trajectory.
base: one_digit_prodmp_mse.yaml
name: one_digit_nn_dmp
model:
  mp:
    kind: dmp
