# The known-answer task (bandit.yaml) for BBRL: the same task, policy, critic and budget as TCE's.
base: bandit.yaml
name: bandit_bbrl
algo: bbrl
