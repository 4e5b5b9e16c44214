# macn_sweep grid: ma_ac_ar on circuit2 with PPO-style rollout reuse on 64 envs and success
# annealing, on top of the default recipe (issue 13): 4 passes over each 64 x 30 rollout in 4
# groups of 16 envs, PPO's clipped surrogate, GAE 0.95, the step size falling with the rolling
# success past 0.7. Each trial is the plain run
#   macn_train --world circuit2 --seed S --num-envs 64 --set a2c.epochs=4
#              --set a2c.minibatches=4 --set a2c.trace_decay=0.95 --set success_annealing_from=0.7
#   macn_sweep params/sweep_circuit2_reuse_n64.yaml --out runs/sweep_circuit2_reuse_n64 --num-cpus 3
worlds: [circuit2]
variants: [ma_ac_ar]
seeds: [0, 1, 2]
steps: 1000000
num_envs: 64
eval_episodes: 50
set:
  a2c.epochs: 4
  a2c.minibatches: 4
  a2c.trace_decay: 0.95
  success_annealing_from: 0.7
