# macn_sweep grid: the SB3 peers on circuit2 with the default recipe's env settings (issue 13),
# the same 1M env-step budget as params/train_circuit2.yaml. Needs requirements-peers.txt and a
# source checkout (bench/peers.py).
#   macn_sweep params/sweep_circuit2_peers.yaml --out runs/sweep_circuit2_peers
worlds: [circuit2]
variants: []
peers: [ppo, a2c]
seeds: [0, 1, 2]
steps: 1000000
eval_episodes: 200
