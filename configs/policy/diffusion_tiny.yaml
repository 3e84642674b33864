# Diffusion Policy, tiny CPU setting (low-dim state + object nodes; ~0.5M parameters).
policy:
  type: diffusion
  n_obs_steps: 2
  horizon: 8
  n_action_steps: 4
  drop_n_last_frames: 3
  down_dims: [32, 64]
  diffusion_step_embed_dim: 32
  kernel_size: 3
  use_group_norm: true
  pretrained_backbone_weights: null
  noise_scheduler_type: DDIM
  num_train_timesteps: 50
  num_inference_steps: 5
  optimizer_lr: 0.001
  scheduler_warmup_steps: 50
  normalization_mapping: {VISUAL: MEAN_STD, STATE: MIN_MAX, ENV: MIN_MAX, ACTION: MIN_MAX}
eval_policy:
  noise_scheduler_type: DDIM
  num_inference_steps: 5
batch_size: 32
steps: 2000
eval_freq: 500
eval_episodes: 20
