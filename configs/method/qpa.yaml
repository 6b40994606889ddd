# @package _global_
# QPA: near on-policy queries (last 10 episodes), one reward member, hybrid replay (omega = 0.5 over the last 10
# episodes) while feedback continues, temporal augmentation (tau = 10).
method: {name: qpa}
reward: {learned: true, aug_ratio: 10, ensemble_size: 1}
sampler: {name: recent, query_buffer_episodes: 10}
replay_mixing: {recent_ratio: 0.5}
