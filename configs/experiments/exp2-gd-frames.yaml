# Experiment 2 (paper Table 2, Fig. TSF): ground-truth dynamics. TimeSformer
# sees 1, 2, 4 or 8 simulator frames taken 1 s apart.
name: exp2
title: "Exp. 2: LfD with ground-truth dynamics (TimeSformer, 1-8 frames)"
question: >-
  How much does seeing the true future help? The upper bound of reasoning
  from dynamics, as a function of the frames seen.
setups: [within, cross]
folds: [0]
figures: [frames_curve]
cells:
  - id: random
    label: random
    scorer: random
    published: RAND
  - &gd
    id: gd-nf1
    label: TimeSformer, 1 frame
    published: TimeSformer, 1 frame
    model: timesformer
    input: clip
    num_frames: 1
  - <<: *gd
    id: gd-nf2
    label: TimeSformer, 2 simulator frames
    published: TimeSformer, 2 simulator frames
    num_frames: 2
  # The 4-frame cell runs 3 seeds too: the goals put it against LfI and
  # against 8 frames, each with an interval over seeds and tasks. A
  # video-CNN GD-4 seed costs about 17 min of training and scoring on 2 cores.
  - <<: *gd
    id: gd-nf4
    label: TimeSformer, 4 simulator frames
    published: TimeSformer, 4 simulator frames
    num_frames: 4
    seeds: [0, 1, 2]
  # The 8-frame cell runs 3 seeds: it is the one above LfI at the cpu scale,
  # and its gap belongs beside its own spread (the CNN set: 50.00 and 53.97
  # for seeds 0 and 1 on within fold 0, results/exp2-cpu-cnn; the tiny
  # transformers: 34.22, 24.51, 26.70). A video-CNN GD-8 seed costs about
  # 40 min of training and scoring on 2 cores.
  - <<: *gd
    id: gd-nf8
    label: TimeSformer, 8 simulator frames
    published: TimeSformer, 8 simulator frames
    num_frames: 8
    seeds: [0, 1, 2]
