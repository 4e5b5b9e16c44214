# macn_train preset: the paper's recipe, literally, for levine_world (no deviation from paper §IV.A).
# Keys: the fields of macn_nav.training.settings.TrainSettings; flags override them.
# Its measured result is in BENCHMARKS.md ("The paper's recipe"); the default recipe,
# params/train_levine_world.yaml, names each deviation from this one.
world: levine_world
variant: ma_ac_ar
episodes: 4000              # paper Table I: 4,000 training episodes
num_envs: 16                # parallel actors (not given in the paper)
seed: 0
random_start: false         # every episode from the world's start
route_start_fraction: 0.0
imitation_episodes: 0       # no teacher
randomization: nominal
episode_steps: 500          # paper: 500-step episodes
collision_reward: 0.0       # a crash only ends the episode
initialisation: default     # torch's layer defaults
checkpoint_every: 250
rolling_window: 100
a2c:
  rollout_steps: 30         # paper: 30-step returns
  discount: 0.95            # paper: gamma 0.95
  value_coefficient: 0.5    # paper: alpha 0.5
  entropy_coefficient: 0.01 # paper: beta 0.01
  state_prediction_weight: 0.2   # paper: lambda_SP
  reward_prediction_weight: 0.1  # paper: lambda_RP
  action_prediction_weight: 0.1  # paper: lambda_AP
  state_prediction_bound: 2.0    # paper: eta_SP
  reward_prediction_bound: 2.0   # paper: eta_RP
  reward_scale: 1.0         # rewards as they are
  learning_rate: 0.0001     # paper: Adam 1e-4
  max_grad_norm: 0.5        # not given in the paper: the usual A2C value
  normalize_advantages: false
  bootstrap_truncation: false
  state_prediction_per_feature: false
  reward_prediction_scaled: false
