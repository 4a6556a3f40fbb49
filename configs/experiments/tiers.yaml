# Both PHYRE tiers side by side (PHYRE-B: one red ball; PHYRE-2B: two), both
# setups of fold 0: the baselines (RAND, MEM), PHYRE's DQN (FiLM action), the
# LfI ViT and the 4-frame GD TimeSformer, 3 seeds each; on the cross setups
# also PHYRE's online agents, MEM-O and DQN-O (lfid.online). The ball-tier cells are the demo's,
# exp1's and action-input's, so a home that ran those reuses them. The
# two-ball tier has no published values here and no heat maps (its actions
# place two balls).
name: tiers
title: "Both tiers: PHYRE-B and PHYRE-2B, fold 0"
question: >-
  Do the learning mechanisms rank the same way when an action places two
  balls instead of one?
setups: [within, 2b-within, cross, 2b-cross]
folds: [0]
cells:
  - id: random
    label: RAND
    scorer: random
    published: RAND
  - id: mem
    label: MEM
    scorer: mem
    # PHYRE's MEM re-ranks 1,000 candidates, 100,000 on two-ball within
    # (agents/run_experiment.py, mem_ranks).
    ranks: {paper: {within: 1000, cross: 1000, 2b-within: 100000, 2b-cross: 1000}}
  - id: dqn
    label: DQN (ResNet-18 + FiLM action)
    published: DQN
    model: dqn
    input: scene
    seeds: [0, 1, 2]
    # PHYRE's DQN ranks 10,000 on ball within, 1,000 on ball cross, 100,000 on
    # both two-ball setups (agents/run_experiment.py, dqn_ranks).
    ranks: {paper: {within: 10000, cross: 1000, 2b-within: 100000, 2b-cross: 100000}}
  - id: mem-o
    label: MEM-O (online)
    scorer: mem
    ranks: {paper: {within: 1000, cross: 1000, 2b-within: 100000, 2b-cross: 1000}}
    # PHYRE's mem_onlines: 10 on ball cross, 1 on two-ball cross, 0 within.
    online: {cross: 10, 2b-cross: 1}
  - id: dqn-o
    label: DQN-O (online)
    model: dqn
    input: scene
    seeds: [0, 1, 2]
    ranks: {paper: {within: 10000, cross: 1000, 2b-within: 100000, 2b-cross: 100000}}
    # PHYRE's dqn_onlines: 5 fine-tune iterations on both cross setups, 0 within.
    online: {cross: 5, 2b-cross: 5}
  - id: vit
    label: ViT (LfI)
    published: ViT
    model: vit
    seeds: [0, 1, 2]
  - id: gd-nf4
    label: TimeSformer, 4 simulator frames (GD)
    published: TimeSformer, 4 simulator frames
    model: timesformer
    input: clip
    num_frames: 4
    seeds: [0, 1, 2]
