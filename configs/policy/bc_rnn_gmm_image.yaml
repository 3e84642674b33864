# BC-RNN-GMM, robomimic / MimicGen image setting (GPU scale; ~35M parameters with two cameras).
# agentview + wrist 84x84 RGB, ResNet18 (random init) + spatial softmax (32 kp) + linear 64, random crop 76x76.
# 600 epochs x 500 steps, eval every 20 epochs with 50 rollouts.
policy:
  type: bc_rnn_gmm
  seq_length: 10
  rnn_horizon: 10
  rnn_hidden_dim: 1000
  rnn_num_layers: 2
  gmm_num_modes: 5
  gmm_min_std: 0.01
  vision_backbone: resnet18
  spatial_softmax_num_keypoints: 32
  image_feature_dim: 64
  crop_shape: [76, 76]
  crop_is_random: true
  optimizer_lr: 0.0001
batch_size: 16
steps: 300000
eval_freq: 10000
eval_episodes: 50
