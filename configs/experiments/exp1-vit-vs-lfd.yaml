# Experiment 1 (paper Table 1): is learning from intuition enough?
# The LfI ViT beside the published LfD models (Dec [Joint], RPIN), and PHYRE's
# DQN (ResNet-18 on the scene, the action by FiLM; lfid.models.dqn) run here
# beside its published row: at the paper scale with PHYRE's recipe
# (lfid.train_config.PHYRE_DQN_RECIPE) on every valid action of the 100k cache.
name: exp1
title: "Exp. 1: LfI (ViT) against published LfD models"
question: >-
  Does an image classifier that sees only the first frame, with the action's
  red ball drawn in, rival models that predict the dynamics?
setups: [within, cross]
folds: [0]
published_rows: ["Dec [Joint]", RPIN]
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
  - id: dqn
    label: DQN (PHYRE's, ResNet-18 + FiLM action)
    published: DQN
    model: dqn
    input: scene
    heatmaps: true
    # PHYRE's final DQN runs rank 10,000 candidates on ball within and 1,000 on
    # ball cross (agents/run_experiment.py, dqn_ranks; phyre issue 15).
    ranks: {paper: {within: 10000, cross: 1000, 2b-within: 100000, 2b-cross: 100000}}
  # PHYRE's online DQN (DQN-O) on the cross setup: the same runs, fine-tuned
  # 5 iterations on each test task's attempts in turn (lfid.online; PHYRE's
  # dqn_onlines: 0 within, so the offline DQN there).
  - id: dqn-o
    label: DQN-O (online, fine-tuned on each test task's attempts)
    model: dqn
    input: scene
    ranks: {paper: {within: 10000, cross: 1000, 2b-within: 100000, 2b-cross: 100000}}
    online: {cross: 5, 2b-cross: 5}
  # PHYRE's memorisation agents: MEM, and MEM-O, which weighs the test tasks'
  # attempts in (PHYRE's mem_onlines: 10 on ball cross, 0 within).
  - id: mem
    label: MEM
    scorer: mem
    ranks: {paper: {within: 1000, cross: 1000, 2b-within: 100000, 2b-cross: 1000}}
  - id: mem-o
    label: MEM-O (online)
    scorer: mem
    ranks: {paper: {within: 1000, cross: 1000, 2b-within: 100000, 2b-cross: 1000}}
    online: {cross: 10, 2b-cross: 1}
