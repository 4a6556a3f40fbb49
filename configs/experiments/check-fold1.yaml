# A check of the cpu recipe on a fold it was not tuned on (the recipe was
# tuned on fold 0's train split against its dev split): LfI against GD on 8
# simulator frames, 3 seeds each, on within fold 1. Not a paper experiment.
# The ViT cells are the demo's (`lfid experiment demo --folds 1` reuses or
# makes them). With the cpu scale's CNN set, a GD-8 seed took 29-33 min of
# training and scoring on 2 cores (5,657 s for the three with their data).
name: check-fold1
title: "The cpu recipe on another fold: LfI against GD on 8 frames"
question: >-
  Does the ordering seen on fold 0 (GD on 8 frames above LfI on average,
  within its seed spread) hold on a fold the recipe was not tuned on?
setups: [within]
folds: [1]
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
    seeds: [0, 1, 2]
