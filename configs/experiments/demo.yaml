# The CPU demo (`make demo`): LfI and GD on 8 frames against random on
# within fold 0, on the cpu scale's tasks (10 train + dev and 2 test tasks
# of each of the 25 templates), 3 seeds of each learned cell. To fit a
# laptop's coffee break its cells train the cpu scale's families (the pixel
# ResNet and the video CNN) on 32 px frames for 2,000 steps a seed, behind
# timm's deep stem (three 3x3 convolutions instead of the 64-wide 7x7: GD-8
# trains 1.4x and scores 2x faster), sized on fold 0's dev split, never on
# test (tune-demo.yaml, docs/cpu-miniature.md); the cpu experiments train at
# 64 px with the wide stem, so they do not reuse the demo's runs.
name: demo
title: "lfid CPU demo: LfI and GD (8 simulator frames) against random, at 32 px"
question: >-
  The whole pipeline on a laptop: status cache, datasets, training, the
  official AUCCESS protocol, heat maps.
scales: [cpu]
# The demo shows AUCCESS, not the test losses of paper Table 3, so it builds
# no labelled test samples, nor the test tasks' status cache they are drawn
# from (about 45 s of its 20 minutes on 2 cores).
test_losses: false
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
    model_config: {image_size: 32, stem: deep}
    data: {cpu: {resolution: 32}}
    train: {cpu: {max_steps: 2000}}
    heatmaps: true
    seeds: [0, 1, 2]
  - id: gd-nf8
    label: TimeSformer, 8 simulator frames (GD)
    published: TimeSformer, 8 simulator frames
    model: timesformer
    input: clip
    num_frames: 8
    model_config: {image_size: 32, stem: deep}
    data: {cpu: {resolution: 32}}
    train: {cpu: {max_steps: 2000}}
    seeds: [0, 1, 2]
