# Tuning the CPU miniature's recipe (docs/cpu-miniature.md), run with
# `lfid experiment tune-cpu --tune`: trained on fold 0's train split, tested
# on its dev split, so the test tasks are never seen. The cells are the
# recipe before and after tuning, one lever at a time; the defaults of the
# cpu scale are the tuned recipe.
name: tune-cpu
title: "Tuning the cpu recipe (train split against dev split)"
question: >-
  Which data and training levers make the tiny LfI and GD models learn on
  2 cores?
setups: [within]
folds: [0]
# It compares model families by name: a scale's family set (--families)
# leaves them as they are.
keep_models: true
cells:
  - id: random
    label: random
    scorer: random
  - id: vit-before
    label: ViT, before tuning (20 + 20 per task, lr 1e-3, no warm-up)
    model: vit
    data: {cpu: {positives: 20, negatives: 20, near_solved: 0}}
    train: {cpu: {lr: 1.0e-3, warmup: 0.0, max_steps: 2060}}
  - id: vit-all-actions
    label: ViT, every valid action, lr 1e-3, no warm-up
    model: vit
    data: {cpu: {near_solved: 0}}
    train: {cpu: {lr: 1.0e-3, warmup: 0.0}}
  - id: vit
    label: ViT, the cpu recipe (every valid action + 100 near-solved, lr 3e-4, warm-up)
    model: vit
  - id: gd4
    label: TimeSformer 4 frames, the cpu recipe
    model: timesformer
    input: clip
    num_frames: 4
