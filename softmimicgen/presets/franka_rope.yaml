# softmimicgen generate --config=franka_rope --source=DIR --output=DIR   (flags on the command line override these keys)
# A preset shipped inside the package (works from a wheel install). Every key is a field of
# softmimicgen.config.GenerateConfig; `softmimicgen generate --help` lists them all with their defaults.
task: franka_rope
mode: soft            # soft | soft-rpm | mimicgen
num_demos: 1000
max_attempts: 3000
seed: 0
distribution: target  # the wide distribution D'
cameras: true
image_size: 84
shard_size: 4
settle_steps: 10
registration:
  tps:                # mode soft: thin-plate spline on the simulator's nodes (known correspondence)
    bend_coef: 1.0e-5
    rot_coef: [1.0e-4, 1.0e-4, 0.1]
    prealign: true
    normal_offset: 0.0  # m; > 0 adds virtual nodes along the surface normals
  rpm:                # mode soft-rpm: TPS-RPM on a correspondence-free point cloud
    n_iter: 20
    bend_init: 1.0
    bend_final: 1.0e-4
    var_init: 1.0e-2  # m^2
    var_final: null   # m^2; null = from the target cloud's point spacing
    rot_coef: [1.0e-4, 1.0e-4, 0.1]
    outlier_prior: 0.1
    outlier_frac: 1.0e-2
    sinkhorn_iters: 10
    max_points: 300
    prealign: true
