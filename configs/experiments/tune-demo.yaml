# Sizing the CPU demo (issue 44) on dev, run with `lfid experiment tune-demo
# --tune`: trained on fold 0's train split, scored on its dev split, so no
# test task is seen. The demo must train 3 seeds of every learned cell on 2
# cores and show GD above LfI; the cpu scale's 64 px cells take most of an
# hour, so these train the same families on 32 px frames (a quarter of the
# pixels). Two earlier passes on dev chose the sizes (results/tune-demo-cpu-dev,
# results/tune-demo-b-cpu-dev): with 500 standard actions a task and 1,000
# steps, GD-8 at 32 px was level with LfI (30.70 against 28.96, 3 seeds
# each); one seed each gave 35.08 with 1,000 actions, 38.58 with 2,000 steps
# and 42.20 with both, which these cells keep.
name: tune-demo
title: "Sizing the CPU demo: LfI and GD on 8 frames at 32 px (train split against dev split)"
question: >-
  With the deep stem at 32 px and 1,000 standard actions a task, does GD on
  8 frames stand above LfI, and LfI above RAND, on dev, at 2,000 and at
  1,000 steps?
scales: [cpu]
setups: [within]
folds: [0]
cells:
  - id: random
    label: random
    scorer: random
  - id: lfi-deep
    label: pixel ResNet (LfI), deep stem, 32 px, 2,000 steps
    model: vit
    model_config: {image_size: 32, stem: deep}
    data: {cpu: {resolution: 32}}
    train: {cpu: {max_steps: 2000}}
    seeds: [0, 1, 2]
  - id: gd8-deep
    label: video CNN, 8 simulator frames (GD), deep stem, 32 px, 2,000 steps
    model: timesformer
    input: clip
    num_frames: 8
    model_config: {image_size: 32, stem: deep}
    data: {cpu: {resolution: 32}}
    train: {cpu: {max_steps: 2000}}
    seeds: [0, 1, 2]
  - id: gd8-deep-1k
    label: video CNN, 8 simulator frames (GD), deep stem, 32 px, 1,000 steps
    model: timesformer
    input: clip
    num_frames: 8
    model_config: {image_size: 32, stem: deep}
    data: {cpu: {resolution: 32}}
    train: {cpu: {max_steps: 1000}}
    seeds: [0, 1, 2]
  # Pass 5: GD-8 at 1,000 steps was not distinguishable from LfI on dev
  # (4.88 [-0.92, 10.68]), at 2,000 it was (9.08 [3.42, 14.74]), but a demo
  # with it stays near 26 minutes. These try LfI at 1,000 steps and GD-8 at
  # half the widths (1.45x cheaper steps at 32 px).
  - id: lfi-deep-1k
    label: pixel ResNet (LfI), deep stem, 32 px, 1,000 steps
    model: vit
    model_config: {image_size: 32, stem: deep}
    data: {cpu: {resolution: 32}}
    train: {cpu: {max_steps: 1000}}
    seeds: [0, 1, 2]
  - id: gd8-deep-half
    label: video CNN, 8 simulator frames (GD), deep stem, half widths, 32 px, 2,000 steps
    model: timesformer
    input: clip
    num_frames: 8
    model_config: {image_size: 32, stem: deep, channels: [8, 16, 32, 64]}
    data: {cpu: {resolution: 32}}
    train: {cpu: {max_steps: 2000}}
    seeds: [0, 1, 2]
