# Diffusion Policy (Chi et al. 2023, CNN-based) on lerobot's `diffusion` policy, paper settings (GPU scale).
# lerobot 0.6.1 defaults differ (horizon 64, 32 action steps, ImageNet download, batch norm): set explicitly.
# U-Net widths 512/1024/2048 as Chi et al.'s image U-Net (~256M parameters, lerobot's default widths).
# Inputs: observation.state + cameras only (training.image_input_features; no environment_state).
# EMA is not available in lerobot 0.6.1 (no EMA field in DiffusionConfig nor in lerobot-train).
# DDPM 100 steps for training and (as in Chi et al.'s simulation benchmarks) for evaluation: on CPU the tiny
# preset lost half its success with DDIM 10 and all of it with DDIM 5 (see diffusion_tiny.yaml).
policy:
  type: diffusion
  n_obs_steps: 2
  horizon: 16
  n_action_steps: 8
  drop_n_last_frames: 7
  down_dims: [512, 1024, 2048]
  use_group_norm: true
  pretrained_backbone_weights: null
  crop_shape: [76, 76]
  crop_is_random: true
  spatial_softmax_num_keypoints: 32
  noise_scheduler_type: DDPM
  num_train_timesteps: 100
  optimizer_lr: 0.0001
  scheduler_warmup_steps: 500
  normalization_mapping: {VISUAL: MEAN_STD, STATE: MIN_MAX, ENV: MIN_MAX, ACTION: MIN_MAX}
eval_policy:
  noise_scheduler_type: DDPM
  num_inference_steps: 100
batch_size: 64
steps: 200000
eval_freq: 10000
eval_episodes: 50
