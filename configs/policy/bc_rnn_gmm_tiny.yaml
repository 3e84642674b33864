# BC-RNN-GMM, tiny CPU setting (low-dim state + object nodes; ~70k parameters; tests and CPU runs).
# 10,000 steps of batch 32 (~33 passes over 50 generated franka_rope demos): 62.5% on 8 D' rollouts, 2.5-3 min
# with `softmimicgen train` on a loaded 2-core VM (lerobot-train: ~1 h for the same run).
policy:
  type: bc_rnn_gmm
  seq_length: 10
  rnn_horizon: 10
  rnn_hidden_dim: 64
  rnn_num_layers: 2
  gmm_num_modes: 5
  gmm_min_std: 0.01
  optimizer_lr: 0.001
batch_size: 32
steps: 10000
eval_freq: 2500
eval_episodes: 20
