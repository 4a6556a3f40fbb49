# Experiment 5 (beyond the paper): how accurate must dynamics be?
# GD (TimeSformer on 4 simulator frames) is the model with perfect dynamics;
# the same TimeSformer on the first frame alone (GD-1, trained on the same
# clips, which the paper counts as an LfI model) is the one with none.
# Between the two, a ladder of dynamics with a controlled error
# (lfid/degrade.py) finds where the dynamics stop being worth having: the
# crossing is read where the seed-mean curve falls to GD-1. The ViT of exp1
# is drawn for reference only (another architecture, ten times the samples).
# Each rung is scored on degraded clips with the GD run trained on true ones
# (regime test). `regimes: [test, train]` adds GD models trained on the
# degraded clips too, one training per rung and seed (about 10 minutes each
# on 2 cores at the cpu scale, so the cpu run keeps the test regime).
name: exp5
title: "Exp. 5: how accurate must dynamics be? (GD 4 frames on degraded dynamics)"
question: >-
  At what dynamics error does reasoning from (approximate) dynamics fall to
  the level of the same model without dynamics (the first frame alone)?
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
  - id: gd-nf1
    label: TimeSformer, 1 frame
    published: TimeSformer, 1 frame
    model: timesformer
    input: clip
    num_frames: 1
  - id: gd-nf4
    label: TimeSformer, 4 simulator frames
    published: TimeSformer, 4 simulator frames
    model: timesformer
    input: clip
    num_frames: 4
ladder:
  of: gd-nf4
  lfi: gd-nf1
  reference: vit
  # One blur level and the far end, 3 seeds each: at the cpu scale on 2 cores
  # a blurred rung's scoring takes about 6 minutes, a still one's 3.5. More
  # rungs, 3 scorings each: `displace: [0.05]` (each moving body shifted,
  # offset per second as a fraction of the image) and `perturb: [0.02, 0.1]`
  # (the true future of a neighbouring action, sigma of the action space).
  kinds:
    # visual: blur width per second, fraction of the image
    blur: [0.02]
    # no motion: frame 0 repeated
    still: [1]
  regimes: [test]
  seeds: [0, 1, 2]
