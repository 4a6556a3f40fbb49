# A probe of the cpu recipe on within fold 2, which no recipe was tuned on:
# RAND, LfI with 3 seeds (fold 1's pixel-ResNet seeds trained in 183-225 s)
# and GD on 8 frames with seed 0 (fold 1's trained in 995-1,290 s),
# check-fold1's cells.
name: check-fold2
title: "The cpu recipe on a third fold: LfI (3 seeds) against GD on 8 frames (1 seed)"
question: >-
  Does GD on 8 frames stay above LfI on a third fold nobody tuned on?
setups: [within]
folds: [2]
cells:
  - id: random
    label: random
    scorer: random
    published: RAND
  - id: vit
    label: ViT (LfI)
    published: ViT
    model: vit
    seeds: [0, 1, 2]
  - id: gd-nf8
    label: TimeSformer, 8 simulator frames
    published: TimeSformer, 8 simulator frames
    model: timesformer
    input: clip
    num_frames: 8
