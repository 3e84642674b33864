# Diffusion Policy, tiny CPU setting (low-dim state + object nodes; ~0.26M parameters).
# Settings: 2 observation steps, horizon 8 (0.4 s at 20 Hz), 4 actions executed per chunk, DDPM with 50 training
# timesteps (squaredcos_cap_v2 betas, epsilon prediction, lerobot's defaults), lr 1e-3 with 50 warm-up steps and
# cosine decay over the run (lerobot's diffusion scheduler preset).
# What it takes to learn franka_rope on CPU (measured 2026-12-15 under the old rope success check, 50 generated demos,
# 8 D' rollouts):
#   12,000 steps (batch 32, ~40 passes over the data; ~15 min with `softmimicgen train` on a loaded 2-core VM)
#   and the full 50-step DDPM chain at evaluation: 75% success. The same checkpoint with DDIM 10 steps: 37.5%,
#   DDIM 5 steps (the old setting): 0%; 4,000 steps with DDPM 50: 0%.
# Levers probed 2026-12-17 (strict check, one training seed 0, D' seeds 100000-100019, DDIM 10, 12,000 steps):
#   100 demos (older wrist-yaw data) 9/20; 200 demos (outputs/ropepol/final/rope_gen200) 11/20; 200 demos with
#   horizon 16 / 8 action steps (the paper's windows) 9/20 at 1.4x the training CPU - so the windows stay 8 / 4.
# Steps (200 demos, 3 training seeds, 50 D' rollouts, DDIM 10): 12,000 steps 40 / 42 / 52% (mean 44.7); 20,000
#   steps (`--steps 20000`, ~16 CPU-min per seed) 60 / 60 / 62% (mean 60.7). The preset keeps 12,000 (other rows).
#   3 seeds on the 200 demos (50 D' rollouts each): 40 / 42 / 52%, max 52, mean 44.7 +- 5.2
#   (recipes/diffusion_cpu_rope.py, outputs/diffusion/gen200_h8_12k).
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
# Evaluation chain: DDIM 10 steps on the DDPM-50-trained model. Measured 2026-12-17 (strict rope success check, 100
# generated demos, 12,000 steps, training seed 0, D' seeds 100000-100019): DDPM 50 10/20, DDIM 10 9/20 - equal
# within noise - at 4.0 vs 10.2 CPU s per rollout (recipes/diffusion_cpu_rope.py, compare.json).
eval_policy:
  noise_scheduler_type: DDIM
  num_inference_steps: 10
batch_size: 32
steps: 12000
eval_freq: 4000
eval_episodes: 20
