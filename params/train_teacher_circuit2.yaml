# macn_train preset for circuit2 with the privileged path teacher (not the default: the
# default recipe, params/train_circuit2.yaml, learns from reward alone). It trained the
# teacher-era weights of BENCHMARKS.md ("With a privileged teacher"); run it with
# --config params/train_teacher_circuit2.yaml. Keys: the fields of TrainSettings.
# Deviations from the paper: rewards scaled by 0.01, gamma 0.99, and a DAgger warm
# start from sim_bridge.scripted.PathTeacher (true pose, hand-drawn paths).
world: circuit2
variant: ma_ac_ar
episodes: 4000              # paper Table I: 4,000 training episodes
num_envs: 16                # parallel actors (not given in the paper)
seed: 0
random_start: true          # starts drawn from the world's start region
route_start_fraction: 0.0   # share of episodes started anywhere on the route
imitation_episodes: 3000    # DAgger warm start from sim_bridge.scripted.PathTeacher (not in the paper)
demonstration_fraction: 0.3 # of those, driven by the teacher: the policy sees the whole detour
a2c_phase_learning_rate: 0.0001  # the A2C phase after the warm start: the paper's 1e-4
randomization: nominal
episode_steps: 500          # paper: 500-step episodes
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
  imitation_weight: 2.0     # lambda_IM of the warm start (not in the paper)
  learning_rate: 0.0005     # paper: 1e-4
  max_grad_norm: 0.5
