# DrQ-v2 on the environment's true reward: the upper bound every preference method is compared with.
name: drqv2
