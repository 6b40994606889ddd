# @package _global_
# PEBBLE (pixel variant of Park et al. 2022): disagreement sampling, relabelling, no temporal augmentation.
method: {name: pebble}
reward: {learned: true, aug_ratio: 1, time_shift: 0, time_crop: 0}
sampler: {name: disagreement, query_buffer_episodes: 20}
