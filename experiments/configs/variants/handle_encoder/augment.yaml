# The handle encoder trained on translated, stretched, blended and per-handle perturbed true SDFs, each perturbed
# item beside its unperturbed twin (the paper trains it on the collection as it is). Its effect:
# docs/experiments/ladder.md, docs/experiments/handle-encoder-one-change-at-a-time.md
handle_encoder:
  augment:
    translation: 0.1
    scale: 0.15
    blend: 0.5
    perturb: 0.1
    sigma: 0.15
    perturb_fraction: 1.0
    off_manifold_keep: 1.0
    sdf_noise: 0.02
    paired: true
