# Sizing the CPU demo (issue 44) on dev, run with `lfid experiment tune-demo
# --tune`: trained on fold 0's train split, scored on its dev split, so no
# test task is seen. The demo must fit 20 minutes on 2 cores, set-up
# included, with 3 seeds of every learned cell, and show GD above LfI: the
# cpu scale's 64 px cells take most of an hour, so these cells train the
# same families on 32 px frames (a quarter of the pixels) for fewer steps,
# in channels-last order (benchmarks/bench_levers.py).
name: tune-demo
title: "Sizing the CPU demo: LfI and GD on 8 frames at 32 px (train split against dev split)"
question: >-
  At 32 px and a few minutes of training a seed, does GD on 8 frames still
  stand above LfI, and LfI above RAND, on dev?
setups: [within]
folds: [0]
cells:
  - id: random
    label: random
    scorer: random
  - id: lfi-32
    label: pixel ResNet (LfI), 32 px, 2,000 steps
    model: vit
    model_config: {image_size: 32}
    data: {cpu: {resolution: 32, num_actions: 500}}
    train: {cpu: {max_steps: 2000, channels_last: true}}
    seeds: [0, 1, 2]
  - id: gd8-32
    label: video CNN, 8 simulator frames (GD), 32 px, 1,000 steps
    model: timesformer
    input: clip
    num_frames: 8
    model_config: {image_size: 32}
    data: {cpu: {resolution: 32, num_actions: 500}}
    train: {cpu: {max_steps: 1000, channels_last: true}}
    seeds: [0, 1, 2]
