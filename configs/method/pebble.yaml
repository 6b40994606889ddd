# @package _global_
# PEBBLE (pixel variant, as the PoLiCER authors ran it): uniform queries in every session (the official
# feed_type 0; `sampler.name=disagreement` is PEBBLE's own paper's rule), relabelling, no temporal augmentation.
method: {name: pebble}
reward: {learned: true, time_shift: 0, time_crop: 0}
