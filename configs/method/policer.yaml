# @package _global_
# PoLiCER: PLS queries (alpha 1, L 10, 30 episodes), CER resets (beta_0 25, rho 0.9, delta 30 / |A|, the last three
# layers of the heads), temporal augmentation (tau = 10).
method: {name: policer}
reward: {learned: true, aug_ratio: 10}
sampler: {name: pls, query_buffer_episodes: 30}
cer: {enabled: true}
