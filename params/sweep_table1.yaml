# macn_sweep grid: the paper's Table I as an ablation, teacher-free (issue 17).
# 4 variants x 3 worlds x 5 seeds = 60 trials, each the world's macn_train preset
# (params/train_<world>.yaml: its step budget, its start curriculum), then 200 evaluation
# episodes from the fixed start, sampled and greedy.
#   macn_sweep params/sweep_table1.yaml --out runs/table1                    # this machine
#   macn_sweep params/sweep_table1.yaml --out /shared/table1 --address auto  # a Ray cluster
worlds: [circuit, circuit2, levine_world]
variants: [ac, ac_ar, ma_ac, ma_ac_ar]
seeds: [0, 1, 2, 3, 4]
eval_episodes: 200
