# Experiment 3 (paper Tables 2 and 3): approximate dynamics. PredRNN-v2
# predicts 3 frames from the first; TimeSformer classifies [first, predicted].
# Serial: the predictor is trained first, then frozen. Parallel: both
# networks are trained together on the summed losses.
name: exp3
title: "Exp. 3: LfD with approximate dynamics (PredRNN-v2 + TimeSformer)"
question: >-
  Does a learned dynamics predictor help the classifier, compared with one
  frame (no dynamics) and four simulator frames (perfect dynamics)?
setups: [within, cross]
folds: [0]
figures: [losses]
cells:
  - id: gd-nf1
    label: TimeSformer, 1 frame
    published: TimeSformer, 1 frame
    model: timesformer
    input: clip
    num_frames: 1
  - id: predrnn
    label: PredRNN-v2 alone (serial, part 1)
    model: predrnn
    input: clip
    num_frames: 4
    evaluate: false
    train: {cpu: {lr: 1.0e-3}}
  - id: ad-serial
    label: PredRNN + TimeSformer, serial
    published: PredRNN + TimeSformer, serial
    model: ad
    input: clip
    num_frames: 4
    predictor_from: predrnn
    model_config: {freeze_predictor: true}
  - id: ad-parallel
    label: PredRNN + TimeSformer, parallel
    published: PredRNN + TimeSformer, parallel
    model: ad
    input: clip
    num_frames: 4
  # GD-4 is the line AD is measured against: 3 seeds. They are the same runs
  # as exp2's GD-4 cell, so whichever experiment runs first in a home trains
  # them and the other reuses them.
  - id: gd-nf4
    label: TimeSformer, 4 simulator frames
    published: TimeSformer, 4 simulator frames
    model: timesformer
    input: clip
    num_frames: 4
    seeds: [0, 1, 2]
