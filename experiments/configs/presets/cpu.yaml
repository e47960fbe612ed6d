# Our best configuration on 2 CPU cores: the faithful small preset, then each departure from the paper as a named
# variant, in the order of the ladder (docs/experiments/ladder.md: one row per entry, measured on the same stages
# and seed). `shape-edit ladder` trains the rows.
defaults:
  - presets/paper-small
  - variants/handles/surface
  - variants/handles/mirror_pairs
  - variants/handle_encoder/centroid_frame
  - variants/handle_encoder/refiner
  - variants/handle_encoder/augment
  - variants/decoder/geometric_init
  - variants/decoder/fourier
  - variants/decoder/warp
  - variants/decoder/warp_only
  - variants/style/pool_batch_norm
  - variants/training/weight_average
  - variants/losses/near_clamp
  - variants/losses/ind_warmup
  - variants/losses/ind_subset
  - variants/losses/ind_decoder_only
  - variants/losses/d_relative
  - variants/losses/cpu_weights
  - variants/decoder/handle_prior
# Variants for one collection (data.family), applied after the preset and before the experiment YAML.
collections:
  chairs:
    - variants/collections/chairs-cpu
