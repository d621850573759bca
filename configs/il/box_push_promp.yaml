# Box pushing, ProMP baseline of Table 3.2: the ProDMP config's network with a ProMP layer (25 bases per DoF
# over the segment's 0.5 s), which has no initial-condition terms, so every replan jumps to the new prediction.
base: box_push.yaml
name: box_push_promp
model:
  mp:
    kind: promp
    init: predicted
