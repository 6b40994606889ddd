# @package _global_
# SURF (Park et al. 2022, as the PoLiCER authors ran it): uniform queries, semi-supervised pseudo-labels (the
# task sets the pool ratio mu and lambda; 16 unlabelled pairs a minibatch, threshold 0.99), temporal cropping
# (no repeats: tau = 1), every reward epoch run (no early stop).
method: {name: surf}
reward: {learned: true, stop_accuracy: null, semi_supervised: {enabled: true}}
