# Tuning the cpu scale's GD family on dev (docs/cpu-miniature.md, issue 25),
# run with `lfid experiment tune-video --tune`: trained on fold 0's train
# split, scored on its dev split, so no test task is seen. 3 seeds a cell.
# Does the video CNN (a ResNet-18 per frame and a temporal convolution)
# learn more from the miniature's clips than the tiny TimeSformer, at equal
# training time? One step of the video CNN costs about twice the
# TimeSformer's (benchmarks/bench_models.py: 0.446 against 0.229 s at 4
# frames, 0.866 against 0.437 s at 8), so it gets half the steps.
# The video CNN's cells come first, so that a run cut short has answered
# the main question (does it put GD-8 above GD-4 and above LfI?) first.
name: tune-video
title: "Tuning the cpu GD family: TimeSformer against a video CNN (train split against dev split)"
question: >-
  At equal training time on the miniature's clips, does a convolutional video
  model separate 4 from 8 frames, and from LfI, better than the tiny
  TimeSformer?
setups: [within]
folds: [0]
# It compares model families by name: a scale's family set (--families)
# leaves them as they are.
keep_models: true
cells:
  - id: random
    label: random
    scorer: random
  - id: video-nf8
    label: video CNN, 8 simulator frames (1,500 steps)
    model: video-resnet
    input: clip
    num_frames: 8
    train: {cpu: {max_steps: 1500}}
    seeds: [0, 1, 2]
  - id: video-nf4
    label: video CNN, 4 simulator frames (1,500 steps)
    model: video-resnet
    input: clip
    num_frames: 4
    train: {cpu: {max_steps: 1500}}
    seeds: [0, 1, 2]
  - id: gd-nf8
    label: TimeSformer, 8 simulator frames (3,000 steps)
    model: timesformer
    input: clip
    num_frames: 8
    seeds: [0, 1, 2]
  - id: gd-nf4
    label: TimeSformer, 4 simulator frames (3,000 steps)
    model: timesformer
    input: clip
    num_frames: 4
    seeds: [0, 1, 2]
