# The handle encoder reads the samples relative to their near-surface centroid and adds it back, so a
# translated shape moves every handle by the translation (beyond the paper's absolute output). Its effect:
# docs/experiments/ladder.md
network:
  handle_encoder:
    wrappers:
      centroid_frame:
        temperature: 0.05
