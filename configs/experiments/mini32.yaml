# The CPU miniature at the demo's sizes (issue 44, item 3): the paper's
# within-template and cross-template columns for RAND, LfI, PHYRE's DQN and
# GD on 1, 2, 4 and 8 simulator frames, 3 seeds of every learned cell, with
# the demo's recipe (32 px frames, timm's deep stem, 2,000 steps), which was
# sized on within fold 0's dev split only (results/tune-demo-deep-cpu-dev). The cpu
# scale's 64 px cells (exp1, exp2) cost 3-4x more a seed; at these sizes a
# setup and fold of this file takes about half an hour on 2 cores with
# `--train-processes 2`. Within fold 0's LfI and GD-8 cells train the
# demo's models (same configs but for the test samples of Table 3, which the
# demo leaves out and training does not read). Run a column at a time:
#   lfid experiment mini32 --setups cross --folds 0 --train-processes 2
name: mini32
title: "The CPU miniature at 32 px: RAND, LfI, DQN and GD on 1, 2, 4 and 8 frames, within and across templates"
question: >-
  With the demo's small recipe, does GD on 4 or 8 simulator frames stand
  above LfI, LfI above RAND, and GD on 1 frame level with LfI, within
  templates and across them?
scales: [cpu]
setups: [within, cross]
folds: [0]
cells:
  - id: random
    label: random
    scorer: random
    published: RAND
  - id: vit
    label: ViT (LfI)
    published: ViT
    model: vit
    model_config: {image_size: 32, stem: deep}
    data: {cpu: {resolution: 32}}
    train: {cpu: {max_steps: 2000}}
    seeds: [0, 1, 2]
  # PHYRE's DQN (exp1) as the cpu scale runs it, on 64 px scenes with its own
  # recipe, not the demo's: the action enters as numbers, not pixels, so the
  # 32 px recipe sized for the drawn ball does not carry over. These are the
  # runs of phyre-agents.yaml (same configs and run ids); its archive,
  # results/phyre-agents-cpu-cnn, holds an earlier code's runs of them.
  - id: dqn
    label: DQN (ResNet-18 + FiLM action)
    published: DQN
    model: dqn
    input: scene
    seeds: [0, 1, 2]
  - &gd
    id: gd-nf1
    label: TimeSformer, 1 frame (GD)
    published: TimeSformer, 1 frame
    model: timesformer
    input: clip
    num_frames: 1
    model_config: {image_size: 32, stem: deep}
    data: {cpu: {resolution: 32}}
    train: {cpu: {max_steps: 2000}}
    seeds: [0, 1, 2]
  - <<: *gd
    id: gd-nf2
    label: TimeSformer, 2 simulator frames (GD)
    published: TimeSformer, 2 simulator frames
    num_frames: 2
  - <<: *gd
    id: gd-nf4
    label: TimeSformer, 4 simulator frames (GD)
    published: TimeSformer, 4 simulator frames
    num_frames: 4
  - <<: *gd
    id: gd-nf8
    label: TimeSformer, 8 simulator frames (GD)
    published: TimeSformer, 8 simulator frames
    num_frames: 8
  # AD (exp3) at the same sizes: PredRNN-v2 on 32 px clips of 4 frames, then
  # the video CNN on [first, 3 predicted], frozen predictor (serial) or
  # jointly (parallel), the recipe's other settings as exp3's; against GD-4
  # and GD-1 above. Not tuned at 32 px.
  - id: predrnn
    label: PredRNN-v2 alone (serial, part 1)
    model: predrnn
    input: clip
    num_frames: 4
    evaluate: false
    model_config: {image_size: 32}
    data: {cpu: {resolution: 32}}
    train: {cpu: {lr: 1.0e-3, max_steps: 2000}}
    seeds: [0, 1, 2]
  - &ad
    id: ad-serial
    label: PredRNN + TimeSformer, serial (AD)
    published: PredRNN + TimeSformer, serial
    model: ad
    input: clip
    num_frames: 4
    predictor_from: predrnn
    model_config: {image_size: 32, freeze_predictor: true, classifier_config: {stem: deep}}
    data: {cpu: {resolution: 32}}
    train: {cpu: {max_steps: 2000}}
    seeds: [0, 1, 2]
  - <<: *ad
    id: ad-parallel
    label: PredRNN + TimeSformer, parallel (AD)
    published: PredRNN + TimeSformer, parallel
    predictor_from: null
    model_config: {image_size: 32, classifier_config: {stem: deep}}
