# Experiment 4 (paper Table 4): three image transformers learning from intuition.
name: exp4
title: "Exp. 4: LfI with ViT, Swin and BEiT"
question: >-
  Is the LfI result a property of one architecture, or of learning from the
  first frame?
setups: [within, cross]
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
  - id: swin
    label: Swin (LfI)
    published: Swin
    model: swin
  - id: beit
    label: BEiT (LfI)
    published: BEiT
    model: beit
