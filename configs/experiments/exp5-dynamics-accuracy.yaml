# Experiment 5 (beyond the paper): how accurate must dynamics be?
# GD (TimeSformer on 4 simulator frames) beats LfI by a wide margin and AD
# (PredRNN + TimeSformer) falls below it: between the two, a ladder of
# dynamics with a controlled error (lfid/degrade.py) finds where a dynamics
# model stops being worth having. Each rung is scored on degraded clips
# after training on true ones (regime test: the same run as gd-nf4) and
# after training on degraded ones (regime train). The 0-error point is
# exp2's gd-nf4 cell and the LfI line exp1's ViT, reused from the store.
name: exp5
title: "Exp. 5: how accurate must dynamics be? (GD 4 frames on degraded dynamics)"
question: >-
  At what dynamics error does reasoning from (approximate) dynamics fall to
  the level of intuition (LfI)?
setups: [within]
folds: [0]
figures: [dynamics_ladder]
cells:
  - id: random
    label: random
    scorer: random
    published: RAND
  - id: vit
    label: ViT (LfI)
    published: ViT
    model: vit
  - id: gd-nf4
    label: TimeSformer, 4 simulator frames
    published: TimeSformer, 4 simulator frames
    model: timesformer
    input: clip
    num_frames: 4
ladder:
  of: gd-nf4
  lfi: vit
  kinds:
    # physically consistent: rollouts from the action perturbed by sigma
    perturb: [0.005, 0.01, 0.02, 0.05, 0.1]
    # visual: blur width / displacement per second, fraction of the image
    blur: [0.01, 0.04]
    displace: [0.02, 0.1]
  regimes: [test, train]
  seeds: [0]
  ad_from: exp3
