# learner_node: online fine-tuning of the policy's weights on the robot (paper §IV.C).
# Keys: the fields of macn_nav.finetune.config.LearnerNodeSettings and LearnerConfig (its A2C
# part without a prefix, its gate under gate.), defaults equal (test/test_finetune_config.py);
# macn_learn_bag --config reads this file too. The reward and update settings are those the
# shipped weights were trained with (params/train_circuit.yaml; test/test_finetune_recipe.py),
# but for the fine-tuning deviations named below (learning rate, alpha, the lambdas).
learner_node:
  ros__parameters:
    checkpoint: ''              # the weights policy_node starts with (same file); '' = shipped circuit
    output_dir: runs/finetune   # learner_state.safetensors, pending.npz, checkpoints/, best.safetensors,
                                # episodes.jsonl; an existing state here is resumed
    end_grace: 0.5              # s to wait after an end event for decisions still in flight, [0, 10]
    publish_best_on_exit: true  # on Ctrl-C, hand the policy the best weights if others drive
    torch_threads: 1            # threads of the update (leave the other cores to the policy), [1, 16]
    step_reward: 1.0            # r_t of a step that ends alive (paper: +1), [-1e4, 1e4]
    goal_reward: 500.0          # added on reaching the goal (paper: 500 circuit/levine, 1000 circuit2)
    collision_reward: -100.0    # r_t of the colliding step (as the shipped weights were trained), [-1e6, 1e6]
    rollout_steps: 30           # T: steps per update = return horizon (paper: 30), [1, 1000]
    discount: 0.99              # gamma (paper: 0.95; the shipped weights: 0.99), [0.01, 1]
    value_coefficient: 0.0      # alpha (paper and training: 0.5; 0 keeps the sim critic as baseline), [0, 100]
    entropy_coefficient: 0.01   # beta, weight of the entropy bonus (paper: 0.01), [0, 100]
    state_prediction_weight: 0.0    # lambda_SP (paper and training: 0.2; 0: encoder left alone), [0, 100]
    reward_prediction_weight: 0.0   # lambda_RP (paper and training: 0.1), [0, 100]
    action_prediction_weight: 0.0   # lambda_AP (paper and training: 0.1), [0, 100]
    state_prediction_bound: 2.0     # eta_SP, largest L_SP used as pseudo-reward (paper: 2), [0, 1e6]
    reward_prediction_bound: 2.0    # eta_RP, largest L_RP used as pseudo-reward (paper: 2), [0, 1e6]
    reward_scale: 0.01          # rewards x this in the update, as in the weights' training, [1e-6, 1e3]
    learning_rate: 0.0001       # Adam, constant (paper: 1e-4; training: 5e-4 falling to 0), [1e-7, 1]
    max_grad_norm: 0.5          # global gradient-norm clip, [1e-3, 100]
    trace_decay: 1.0            # lambda of the lambda-returns; 1 = n-step returns (paper), [0, 1]
    epochs: 1                   # passes over each rollout; > 1 reuses it, clipped (not in the paper), [1, 100]
    anchor_coefficient: 0.0     # weight of KL(last good weights || new) per step; 0 = off (not in the paper), [0, 1e3]
    clip_range: 0.2             # epsilon of the clipped ratio when reused or clipped to pi_b (PPO's 0.2), [1e-3, 10]
    target_kl: 0.0              # stop a reused rollout's passes past 1.5x this KL to the collecting policy; 0 = off (not in the paper), [0, 10]
    clip_to_behaviour: false    # clip pi / pi_b of the recorded decisions to 1 +- clip_range (not in the paper)
    normalize_advantages: true            # standardise A_t per rollout (not in the paper; as trained)
    state_prediction_per_feature: true    # L_SP as a mean over features (not in the paper; as trained)
    reward_prediction_scaled: true        # RP predicts the scaled reward (not in the paper; as trained)
    centre_pseudo_rewards: false          # r_SP + r_RP minus their rollout mean (not in the paper)
    gate.episodes: 5            # K: episodes of new weights vs K of the last good ones, [1, 1000]
    gate.return_margin: 0.2     # roll back when the mean return drops by more than 20 %, [0, 100]
    gate.success_margin: 0.2    # ... or the success rate drops by more than 0.2, [0, 1]
    success_annealing_from: 0.5     # success over the window above which the step shrinks to 0 at 100 %; 1 = off (not in the paper), [0, 1]
    success_annealing_window: 10    # scored episodes that annealing's success rate counts, [1, 1000]
