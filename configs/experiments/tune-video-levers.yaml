# The training levers of the cpu scale's video CNN, on dev (issue 25,
# docs/cpu-miniature.md), run with `lfid experiment tune-video-levers --tune`:
# trained on fold 0's train split, scored on its dev split, so no test task
# is seen. 3 seeds a cell, one lever changed per cell.
# The video CNN on 4 frames is the cell measured: its dev seeds spread the
# most (30.97 +- 3.31 in tune-video, against 45.94 +- 1.76 on 8 frames) and
# a seed costs half an 8-frame one (7-10 min of training, 4-5.5 min of
# scoring on 2 cores).
# The first two cells ask where the seeds diverge: a seed sets the initial
# weights and the data order together, and init_seed / data_seed pin one of
# them. Their seed-0 copies are the baseline's seed 0 (a pinned seed equal
# to the seed is the same run), so each costs 2 new seeds.
name: tune-video-levers
title: "Tuning the cpu GD family: what makes the video CNN's seeds diverge (train split against dev split)"
question: >-
  Do the video CNN's seeds diverge through the initial weights or the data
  order, and does a learning rate, a moving average of the weights or a
  larger batch narrow their spread?
setups: [within]
folds: [0]
# It names its models: a scale's family set (--families) leaves them as they are.
keep_models: true
cells:
  - id: random
    label: random
    scorer: random
  - id: video-nf4
    label: video CNN, 4 frames, the cpu recipe (1,500 steps)
    model: video-resnet
    input: clip
    num_frames: 4
    train: {cpu: {max_steps: 1500}}
    seeds: [0, 1, 2]
  - id: same-order
    label: video CNN, 4 frames, one data order (data_seed 0), the weights by seed
    model: video-resnet
    input: clip
    num_frames: 4
    train: {cpu: {max_steps: 1500, data_seed: 0}}
    seeds: [0, 1, 2]
  - id: same-init
    label: video CNN, 4 frames, one initialisation (init_seed 0), the data order by seed
    model: video-resnet
    input: clip
    num_frames: 4
    train: {cpu: {max_steps: 1500, init_seed: 0}}
    seeds: [0, 1, 2]
  - id: ema
    label: video CNN, 4 frames, scored with a moving average of the weights (decay 0.998)
    model: video-resnet
    input: clip
    num_frames: 4
    train: {cpu: {max_steps: 1500, ema: 0.998}}
    seeds: [0, 1, 2]
  - id: lr-1e-4
    label: video CNN, 4 frames, lr 1e-4 (the recipe's 3e-4)
    model: video-resnet
    input: clip
    num_frames: 4
    train: {cpu: {max_steps: 1500, lr: 1.0e-4}}
    seeds: [0, 1, 2]
  - id: warmup-30
    label: video CNN, 4 frames, warm-up over 30 % of the steps (the recipe's 10 %)
    model: video-resnet
    input: clip
    num_frames: 4
    train: {cpu: {max_steps: 1500, warmup: 0.3}}
    seeds: [0, 1, 2]
  - id: batch-64
    label: video CNN, 4 frames, batch 64 for 750 steps (the same samples as 32 x 1,500)
    model: video-resnet
    input: clip
    num_frames: 4
    train: {cpu: {max_steps: 750, batch_size: 64}}
    seeds: [0, 1, 2]
  # A data lever, not a training one: cpu-lfd's 50 unsolved clips a task were
  # tuned for the tiny TimeSformer (docs/cpu-miniature.md, row 11), and they
  # leave the GD data with 17k unsolved samples against the LfI data's 188k
  # (train + dev, fold 0). 400 a task is RPIN's count; the steps stay 1,500.
  - id: negatives-400
    label: video CNN, 4 frames, 400 unsolved clips a task (the recipe's 50)
    model: video-resnet
    input: clip
    num_frames: 4
    data: {cpu: {negatives: 400}}
    train: {cpu: {max_steps: 1500}}
    seeds: [0, 1, 2]
