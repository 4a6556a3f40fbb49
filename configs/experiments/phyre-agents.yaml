# PHYRE's own agents on PHYRE's protocol, both tiers and both setups of fold
# 0: RAND, MEM, the DQN, and the online agents that learn from the test
# tasks' attempts in turn, MEM-O and DQN-O (lfid.online), on the cross
# setups where PHYRE ran them (agents/run_experiment.py: dqn_onlines and
# mem_onlines; their within settings are 0, the offline agents). Rank sizes
# are PHYRE's at the paper scale (dqn_ranks, mem_ranks); at the cpu scale
# every cell ranks the scale's candidates.
name: phyre-agents
title: "PHYRE's agents: RAND, MEM, MEM-O, DQN and DQN-O on both tiers, fold 0"
question: >-
  Does learning from the test tasks' own attempts, as PHYRE's online agents
  do, help where the test templates were never trained on?
setups: [within, cross, 2b-within, 2b-cross]
folds: [0]
cells:
  - id: random
    label: RAND
    scorer: random
    published: RAND
  - id: mem
    label: MEM
    scorer: mem
    ranks: {paper: {within: 1000, cross: 1000, 2b-within: 100000, 2b-cross: 1000}}
  - id: mem-o
    label: MEM-O (online)
    scorer: mem
    ranks: {paper: {within: 1000, cross: 1000, 2b-within: 100000, 2b-cross: 1000}}
    online: {cross: 10, 2b-cross: 1}
  - id: dqn
    label: DQN (ResNet-18 + FiLM action)
    published: DQN
    model: dqn
    input: scene
    seeds: [0, 1, 2]
    ranks: {paper: {within: 10000, cross: 1000, 2b-within: 100000, 2b-cross: 100000}}
  - id: dqn-o
    label: DQN-O (online)
    model: dqn
    input: scene
    seeds: [0, 1, 2]
    ranks: {paper: {within: 10000, cross: 1000, 2b-within: 100000, 2b-cross: 100000}}
    online: {cross: 5, 2b-cross: 5}
