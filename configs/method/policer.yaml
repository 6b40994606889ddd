# @package _global_
# PoLiCER: PLS queries (alpha 1, L 10, 30 episodes), CER resets, temporal augmentation (tau = 10).
method: {name: policer}
reward: {learned: true, aug_ratio: 10}
sampler: {name: pls, alpha: 1.0, pool_scale: 10, query_buffer_episodes: 30}
cer: {enabled: true, beta0: 25, rho: 0.9, delta_numerator: 30, reset_layers: 3, scope: heads}
