# The CPU demo (`make demo`): LfI and GD against random on within fold 0, at
# the cpu scale (the CPU miniature: 10 train and 2 test tasks of each of the
# 25 templates). Its cells are exp1's ViT and exp2's 4-frame TimeSformer (at
# the cpu scale, whose families are the CNN set, the pixel ResNet and the
# video CNN), so the experiments reuse what the demo trained. The LfI cell
# runs 3 seeds; the GD cell one, since a video-CNN GD-4 seed costs about 17
# of the demo's 42 minutes on 2 cores (results/demo-cpu-cnn).
name: demo
title: "lfid CPU demo: LfI (ViT) and GD (TimeSformer, 4 frames) against random"
question: >-
  The whole pipeline on a laptop: status cache, datasets, training, the
  official AUCCESS protocol, heat maps.
setups: [within]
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
    heatmaps: true
    seeds: [0, 1, 2]
  - id: gd-nf4
    label: TimeSformer, 4 simulator frames (GD)
    published: TimeSformer, 4 simulator frames
    model: timesformer
    input: clip
    num_frames: 4
