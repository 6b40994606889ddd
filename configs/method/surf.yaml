# @package _global_
# SURF (Park et al. 2022): PEBBLE + semi-supervised pseudo-labels (Table 10: mu, 0.99, lambda per task)
# + temporal cropping (no repeats: tau = 1).
method: {name: surf}
reward: {learned: true, aug_ratio: 1, semi_supervised: {enabled: true, threshold: 0.99}}
sampler: {name: disagreement, query_buffer_episodes: 20}
