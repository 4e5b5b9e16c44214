# macn_sweep grid: ma_ac_ar against the SB3 peers on the same env settings (issue 13).
# Needs the peers' packages (pip install -r requirements-peers.txt) and a source checkout
# (bench/peers.py). Every learner trains for the same env-step budget.
#   macn_sweep params/sweep_peers.yaml --out runs/peers_sweep
worlds: [circuit, circuit2, levine_world]
variants: [ma_ac_ar]
peers: [ppo, a2c]
seeds: [0, 1, 2]
steps: 600000
eval_episodes: 200
