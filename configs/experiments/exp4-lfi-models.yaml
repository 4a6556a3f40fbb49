# Experiment 4 (paper Table 4): three image transformers learning from intuition.
name: exp4
title: "Exp. 4: LfI with ViT, Swin and BEiT"
question: >-
  Is the LfI result a property of one architecture, or of learning from the
  first frame?
setups: [within, cross]
folds: [0]
# It compares model families by name: a scale's family set (--families)
# leaves them as they are.
keep_models: true
cells:
  - id: random
    label: random
    scorer: random
    published: RAND
  - id: vit
    label: ViT (LfI)
    published: ViT
    model: vit
  - id: swin
    label: Swin (LfI)
    published: Swin
    model: swin
  - id: beit
    label: BEiT (LfI)
    published: BEiT
    model: beit
  # The paper's text (LfI trained "with an equal number of actions per task as
  # in RPIN": 100 solved + 400 unsolved) against its code (up to 1,000 +
  # 1,000, the scale's image data, the cells above); docs/paper-scale.md.
  - id: vit-rpin
    label: ViT (LfI), RPIN's 100 + 400 actions per task
    model: vit
    data: {paper: {positives: 100, negatives: 400},
           cpu: {positives: 100, negatives: 400, near_solved: 0}}
  # Beyond the paper: on the same ResNet-18 trunk, is the action better given
  # as pixels (the red ball drawn into the first frame, LfI) or as numbers
  # (FiLM, PHYRE's DQN)? 3 seeds each, compared with intervals. At the cpu
  # scale both train on the same actions (every valid one of the status
  # cache's 1,000, no near-solved draws); at the paper scale each on its own
  # paper data (first frames of 1,000 + 1,000 per task; every valid action of
  # the 100k), since first frames of all 100k actions would not fit a disk.
  - id: pixel-resnet
    label: ResNet-18, the action drawn in (pixels)
    model: pixel-resnet
    data: {cpu: {near_solved: 0}}
    seeds: [0, 1, 2]
  - id: film-resnet
    label: ResNet-18, the action by FiLM (PHYRE's DQN)
    published: DQN
    model: dqn
    input: scene
    seeds: [0, 1, 2]
