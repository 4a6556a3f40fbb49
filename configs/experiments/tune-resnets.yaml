# Tuning the cpu scale's two ResNet-18 families on dev (docs/cpu-miniature.md),
# run with `lfid experiment tune-resnets --tune`: trained on fold 0's train
# split, scored on its dev split, so no test task is seen. 3 seeds a cell.
# - the DQN (the action by FiLM) at the cpu recipe (3,000 steps, warm-up,
#   mirroring, clipping) against the same at half the steps;
# - the pixel ResNet (the action drawn in, LfI) against the tiny ViT, the
#   cpu scale's LfI model: does a convolutional trunk learn more from the
#   miniature's data?
name: tune-resnets
title: "Tuning the cpu ResNet-18 families (train split against dev split)"
question: >-
  How long must the cpu DQN train, and does a convolutional LfI model beat
  the tiny ViT on the miniature's data?
setups: [within]
folds: [0]
# It compares model families by name: a scale's family set (--families)
# leaves them as they are.
keep_models: true
cells:
  - id: random
    label: random
    scorer: random
  - id: dqn
    label: DQN, the cpu recipe (3,000 steps)
    model: dqn
    input: scene
    seeds: [0, 1, 2]
  - id: vit
    label: ViT (LfI), the cpu recipe
    model: vit
    seeds: [0, 1, 2]
  - id: dqn-1500
    label: DQN, 1,500 steps
    model: dqn
    input: scene
    train: {cpu: {max_steps: 1500}}
    seeds: [0, 1, 2]
  - id: pixel-resnet
    label: ResNet-18, the action drawn in (LfI)
    model: pixel-resnet
    seeds: [0, 1, 2]
