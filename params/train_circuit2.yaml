# macn_train preset for circuit2: the default recipe, learning from reward alone (no teacher).
# Keys: the fields of macn_nav.training.settings.TrainSettings; flags override them.
# The paper's recipe is params/train_paper_circuit2.yaml; every deviation from it is named
# here with "not in the paper" and has its own ablation row in BENCHMARKS.md ("Recipe").
world: circuit2
variant: ma_ac_ar
episodes: null              # no episode budget: the step budget below
steps: 1000000              # environment-step budget (the paper counts 4,000 episodes)
num_envs: 16                # parallel actors (not given in the paper)
seed: 0
random_start: true          # not in the paper: starts drawn from the world's start region
route_start_fraction: 0.0   # not in the paper: share of episodes started on the route
imitation_episodes: 0       # no teacher (the paper's setting)
randomization: nominal
episode_steps: 500          # paper: 500-step episodes
collision_reward: -100.0    # not in the paper's text (its Table I implies a crash penalty)
initialisation: orthogonal  # not in the paper: orthogonal weights, near-uniform first policy
learning_rate_schedule: linear  # not in the paper: the step size falls linearly to 0 by the end
checkpoint_every: 250
rolling_window: 100
a2c:
  rollout_steps: 30         # paper: 30-step returns
  discount: 0.99            # paper: 0.95 (the goal reward is invisible beyond ~60 steps at 0.95)
  value_coefficient: 0.5    # paper: alpha 0.5
  entropy_coefficient: 0.01 # paper: beta 0.01
  state_prediction_weight: 0.2   # paper: lambda_SP
  reward_prediction_weight: 0.1  # paper: lambda_RP
  action_prediction_weight: 0.1  # paper: lambda_AP
  state_prediction_bound: 2.0    # paper: eta_SP
  reward_prediction_bound: 2.0   # paper: eta_RP
  reward_scale: 0.01        # not in the paper: keeps the value error from swamping the update
  learning_rate: 0.0005     # paper: 1e-4
  max_grad_norm: 0.5        # not given in the paper: the usual A2C value
  normalize_advantages: true          # not in the paper
  bootstrap_truncation: true          # not in the paper: a time limit is not a terminal state
  state_prediction_per_feature: true  # not in the paper: L_SP stays inside eta_SP
  reward_prediction_scaled: true      # not in the paper: RP predicts the scaled reward
