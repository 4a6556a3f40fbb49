# A one-seed probe of the cpu recipe on within fold 2, which no recipe was
# tuned on: RAND, LfI and GD on 8 frames, seed 0 each (check-fold1's cells).
name: check-fold2
title: "The cpu recipe on a third fold: LfI against GD on 8 frames, one seed"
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
  - id: gd-nf8
    label: TimeSformer, 8 simulator frames
    published: TimeSformer, 8 simulator frames
    model: timesformer
    input: clip
    num_frames: 8
