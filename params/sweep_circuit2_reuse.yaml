# macn_sweep grid: ma_ac_ar on circuit2 with PPO-style rollout reuse on top of the default recipe
# (issue 13): 4 passes over each rollout in 4 groups of envs, PPO's clipped surrogate, GAE 0.95.
# Each trial is the plain run
#   macn_train --world circuit2 --seed S --set a2c.epochs=4 --set a2c.minibatches=4
#              --set a2c.trace_decay=0.95
#   macn_sweep params/sweep_circuit2_reuse.yaml --out runs/sweep_circuit2_reuse
worlds: [circuit2]
variants: [ma_ac_ar]
seeds: [0, 1, 2]
steps: 1000000
eval_episodes: 200
set:
  a2c.epochs: 4
  a2c.minibatches: 4
  a2c.trace_decay: 0.95
