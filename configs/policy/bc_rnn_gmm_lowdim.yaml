# BC-RNN-GMM, robomimic / MimicGen low-dim setting (GPU scale; ~2M parameters).
# Source: robomimic bc_rnn low-dim config; MimicGen uses lr 1e-3. 2,000 epochs x 100 steps, eval every 50 epochs.
# Use: softmimicgen.policies.presets.policy_flags("bc_rnn_gmm_lowdim") -> lerobot-train flags.
policy:
  type: bc_rnn_gmm
  seq_length: 10
  rnn_horizon: 10
  rnn_hidden_dim: 400
  rnn_num_layers: 2
  gmm_num_modes: 5
  gmm_min_std: 0.01
  optimizer_lr: 0.001
  optimizer_grad_clip_norm: 10.0
batch_size: 100
steps: 200000
eval_freq: 5000
eval_episodes: 50
