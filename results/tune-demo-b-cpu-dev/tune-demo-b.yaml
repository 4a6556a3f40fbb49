name: tune-demo-b
title: "Sizing the CPU demo, second pass: which cut took GD-8's gain (train against dev)"
question: >-
  At 32 px, does GD on 8 frames gain from 1,000 standard actions a task (the
  cpu scale's) or from twice the steps?
setups: [within]
folds: [0]
cells:
  - id: random
    label: random
    scorer: random
  - id: gd8-32-a1000
    label: video CNN, 8 frames, 32 px, 1,000 actions, 1,000 steps
    model: timesformer
    input: clip
    num_frames: 8
    model_config: {image_size: 32}
    data: {cpu: {resolution: 32}}
    train: {cpu: {max_steps: 1000, channels_last: true}}
  - id: gd8-32-2000
    label: video CNN, 8 frames, 32 px, 500 actions, 2,000 steps
    model: timesformer
    input: clip
    num_frames: 8
    model_config: {image_size: 32}
    data: {cpu: {resolution: 32, num_actions: 500}}
    train: {cpu: {max_steps: 2000, channels_last: true}}
  - id: gd8-32-a1000-2000
    label: video CNN, 8 frames, 32 px, 1,000 actions, 2,000 steps
    model: timesformer
    input: clip
    num_frames: 8
    model_config: {image_size: 32}
    data: {cpu: {resolution: 32}}
    train: {cpu: {max_steps: 2000, channels_last: true}}
