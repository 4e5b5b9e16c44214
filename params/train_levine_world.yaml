# macn_train preset for levine_world (keys: macn_nav.cli.train.TrainSettings); flags override them.
# Paper §V.A defaults unless a comment says otherwise. The deviations are what trained best in
# the short runs recorded in BENCHMARKS.md (none of them reached the issue's 90 % target yet).
world: levine_world
variant: ma_ac_ar
episodes: 4000              # paper Table I: 4,000 training episodes
num_envs: 32                # parallel actors (not given in the paper)
seed: 0
random_start: true          # starts drawn from the world's start region
route_start_fraction: 1.0   # start curriculum: every episode starts somewhere on the route
randomization: nominal
episode_steps: 500          # paper: 500-step episodes
checkpoint_every: 500
rolling_window: 100
a2c:
  rollout_steps: 30         # paper: 30-step returns
  discount: 0.99            # paper: 0.95 (the +500 goal is invisible beyond ~60 steps at 0.95)
  value_coefficient: 0.5    # paper: alpha 0.5
  entropy_coefficient: 0.05 # paper: beta 0.01 (collapsed to a deterministic policy sooner)
  state_prediction_weight: 0.2   # paper: lambda_SP
  reward_prediction_weight: 0.1  # paper: lambda_RP
  action_prediction_weight: 0.1  # paper: lambda_AP
  state_prediction_bound: 2.0    # paper: eta_SP
  reward_prediction_bound: 2.0   # paper: eta_RP
  learning_rate: 0.0005     # paper: 1e-4 (no success after 1,100 episodes here)
  max_grad_norm: 0.5
