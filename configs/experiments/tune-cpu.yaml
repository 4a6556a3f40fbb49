# Tuning the cpu miniature's recipe (issue 14), run with `--tune`: trained on
# fold 0's train split, tested on its dev split, so the test tasks are never
# seen. Each cell changes one lever against the cell above it.
name: tune-cpu
title: "Tuning the cpu recipe (train split against dev split)"
question: >-
  Which data, model and training levers make the tiny LfI and GD models learn
  on 2 cores?
setups: [within]
folds: [0]
cells:
  - id: random
    label: random
    scorer: random
  - id: vit
    label: ViT, cpu preset (20 + 20 per task)
    model: vit
  - id: vit-near40
    label: ViT, + 40 near-solved draws per task
    model: vit
    data: {cpu: {near_solved: 40, near_sigma: 0.02}}
  - id: vit-near100-p50
    label: ViT, 50 + 50 per task, + 100 near-solved
    model: vit
    data: &more {cpu: {positives: 50, negatives: 50, near_solved: 100, near_sigma: 0.02}}
  - id: vit-near100-p50-wide
    label: ViT 128 x 4, 50 + 50 per task, + 100 near-solved
    model: vit
    model_config: {embed_dim: 128, depth: 4, num_heads: 4}
    data: *more
  - id: gd4
    label: TimeSformer 4 frames, cpu preset
    model: timesformer
    input: clip
    num_frames: 4
    train: {cpu: {lr: 3.0e-4, epochs: 8}}
  - id: gd4-near100-p50
    label: TimeSformer 4 frames, 50 + 50 per task, + 100 near-solved (same steps)
    model: timesformer
    input: clip
    num_frames: 4
    train: {cpu: {lr: 3.0e-4, epochs: 8, max_steps: 1624}}
    data: *more
