# Experiment 1 (paper Table 1): is learning from intuition enough?
# The LfI ViT beside the published LfD models (Dec [Joint], RPIN) and DQN.
name: exp1
title: "Exp. 1: LfI (ViT) against published LfD models"
question: >-
  Does an image classifier that sees only the first frame, with the action's
  red ball drawn in, rival models that predict the dynamics?
setups: [within, cross]
folds: [0]
published_rows: [DQN, "Dec [Joint]", RPIN]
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
