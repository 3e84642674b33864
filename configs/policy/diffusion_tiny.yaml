# Diffusion Policy, tiny CPU setting (low-dim state + object nodes; ~0.26M parameters).
# What it takes to learn franka_rope on CPU (measured 2026-12-15, 50 generated demos, 8 D' rollouts):
#   12,000 steps (batch 32, ~40 passes over the data; ~15 min with `softmimicgen train` on a loaded 2-core VM)
#   and the full 50-step DDPM chain at evaluation: 75% success. The same checkpoint with DDIM 10 steps: 37.5%,
#   DDIM 5 steps (the old setting): 0%; 4,000 steps with DDPM 50: 0%.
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
  noise_scheduler_type: DDPM
  num_train_timesteps: 50
  num_inference_steps: 50
  optimizer_lr: 0.001
  scheduler_warmup_steps: 50
  normalization_mapping: {VISUAL: MEAN_STD, STATE: MIN_MAX, ENV: MIN_MAX, ACTION: MIN_MAX}
eval_policy:
  noise_scheduler_type: DDPM
  num_inference_steps: 50
batch_size: 32
steps: 12000
eval_freq: 4000
eval_episodes: 20
