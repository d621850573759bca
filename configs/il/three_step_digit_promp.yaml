# Baseline for three-step writing (Fig. 3.8): the ProMP layer has no initial-condition terms, so each replan
# switches to the new prediction and the executed trajectory can jump at 25 % and 50 %.
base: three_step_digit.yaml
name: three_step_digit_promp
model:
  mp:
    kind: promp
