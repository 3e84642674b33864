# BC-RNN-GMM, tiny CPU setting (low-dim state + object nodes; ~60k parameters; tests and smoke runs).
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
steps: 2000
eval_freq: 500
eval_episodes: 20
