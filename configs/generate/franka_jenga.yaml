# softmimicgen generate --config=configs/generate/franka_jenga.yaml --source=DIR --output=DIR  (flags override these keys)
task: franka_jenga
mode: soft            # soft | soft-rpm | mimicgen
num_demos: 1000
max_attempts: 3000
seed: 0
distribution: target  # the wide distribution D'
cameras: true
image_size: 84
shard_size: 4
settle_steps: 10
