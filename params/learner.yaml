# learner_node: online fine-tuning of the policy's weights on the robot (paper §V).
learner_node:
  ros__parameters:
    checkpoint: ''              # the weights policy_node starts with (same file); '' = shipped circuit
    output_dir: runs/finetune   # learner_state.safetensors, pending.npz, checkpoints/, best.safetensors,
                                # episodes.jsonl; an existing state here is resumed
    step_reward: 1.0            # r_t of a step that ends alive (paper: +1), [-1e4, 1e4]
    goal_reward: 500.0          # added on reaching the goal (paper: 500 circuit/levine, 1000 circuit2)
    collision_reward: 0.0       # r_t of the colliding step, [-1e6, 1e6]
    rollout_steps: 30           # T: steps per update = return horizon (paper: 30), [1, 1000]
    discount: 0.99              # gamma (paper: 0.95; the shipped weights: 0.99), [0.01, 1]
    reward_scale: 0.01          # rewards x this in the update, as in the weights' training, [1e-6, 1e3]
    learning_rate: 0.0001       # Adam (paper: 1e-4), [1e-7, 1]
    max_grad_norm: 0.5          # global gradient-norm clip, [1e-3, 100]
    gate.episodes: 5            # K: episodes of new weights vs K of the last good ones, [1, 1000]
    gate.return_margin: 0.2     # roll back when the mean return drops by more than 20 %
    gate.success_margin: 0.2    # ... or the success rate drops by more than 0.2
    end_grace: 0.5              # s to wait after an end event for decisions still in flight
    publish_best_on_exit: true  # on Ctrl-C, hand the policy the best weights if others drive
    torch_threads: 1            # threads of the update (leave the other cores to the policy)
